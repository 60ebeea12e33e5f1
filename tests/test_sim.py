import mujoco
import numpy as np

from mjrl import registry
from mjrl.sim import BatchSim


def test_batch_sim_matches_mj_step():
    task = registry.make("cartpole-swingup")
    sim = BatchSim(task, 5, nthread=2)
    state = sim.reset(np.random.default_rng(1))
    rng = np.random.default_rng(2)
    data = [mujoco.MjData(task.model) for _ in range(5)]
    for i, d in enumerate(data):
        d.qpos[:], d.qvel[:] = state.qpos[i], state.qvel[i]
    for _ in range(10):
        action = rng.uniform(-1.5, 1.5, size=(5, 1))  # some beyond ctrlrange
        state = sim.step(action)
        for i, d in enumerate(data):
            d.ctrl[:] = action[i]
            for _ in range(task.frame_skip):
                mujoco.mj_step(task.model, d)
    for i, d in enumerate(data):
        np.testing.assert_allclose(state.qpos[i], d.qpos, atol=1e-12)
        np.testing.assert_allclose(state.qvel[i], d.qvel, atol=1e-12)
        np.testing.assert_allclose(state.time[i], d.time)
    assert not sim.diverged.any()


def test_divergence_is_flagged_and_contained():
    task = registry.make("pendulum-swingup")
    sim = BatchSim(task, 3, nthread=1)
    state = sim.reset(np.random.default_rng(0))
    state.qvel[1] = np.nan
    sim.set_state(state)
    state = sim.step(np.zeros((3, 1)))
    assert sim.diverged.tolist() == [False, True, False]
    assert np.isfinite(state.qpos[[0, 2]]).all()


def test_reset_is_seeded():
    task = registry.make("cartpole-swingup")
    a = task.initial_batch(np.random.default_rng(7), 4)
    b = task.initial_batch(np.random.default_rng(7), 4)
    c = task.initial_batch(np.random.default_rng(8), 4)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    assert not np.allclose(a.qpos, c.qpos)
