"""The batched sampler loses no accuracy: it matches mj_step on one MjData.

Half-cheetah (gymnasium's HalfCheetah-v5 model, frame skip 5) has contacts,
whose dynamics are chaotic, so this is the demanding case.
"""

from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest

from mjrl import registry
from mjrl.errors import MjrlError
from mjrl.sim import BatchSim
from mjrl.task import State, Task

XML = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "half_cheetah.xml"


class HalfCheetah(Task):
    """Minimal copy of gymnasium's HalfCheetah-v5 (the mirror task may replace it)."""

    name = "half-cheetah-test"
    xml = str(XML)
    horizon = 1000
    frame_skip = 5

    def initial_state(self, rng, n):
        m = self.model
        return (m.qpos0 + rng.uniform(-0.1, 0.1, (n, m.nq)),
                0.1 * rng.standard_normal((n, m.nv)))

    def observe(self, state: State):
        return np.concatenate([state.qpos[:, 1:], state.qvel], axis=1)

    def transition_cost(self, state, action, next_state):
        return -((next_state.qpos[:, 0] - state.qpos[:, 0]) / self.dt
                 - 0.1 * np.sum(action**2, axis=1))


def cheetah() -> Task:
    try:
        task = registry.make("half-cheetah")
        if task.frame_skip == 5 and task.model.nq == 9:
            return task
    except MjrlError:
        pass
    return HalfCheetah()


def reference(task, state, actions):
    """Step each episode on its own MjData with mj_step; states after each control step."""
    m = task.model
    out = np.zeros((len(actions), state.n, m.nq + m.nv))
    for i in range(state.n):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = state.qpos[i], state.qvel[i]
        for h, a in enumerate(actions):
            d.ctrl[:] = a[i]
            mujoco.mj_step(m, d, nstep=task.frame_skip)
            out[h, i] = np.concatenate([d.qpos, d.qvel])
    return out


def batched(sim, state, actions):
    sim.set_state(state)
    out = []
    for a in actions:
        s = sim.step(a)
        out.append(np.concatenate([s.qpos, s.qvel], axis=1))
    return np.stack(out)


@pytest.mark.parametrize("engine", ["rollout", "batch"])
def test_one_and_ten_control_steps_match_mj_step(engine):
    task = cheetah()
    n = 6
    rng = np.random.default_rng(3)
    state = task.initial_batch(rng, n)
    actions = rng.uniform(-1.5, 1.5, size=(10, n, task.act_dim))  # some beyond ctrlrange
    ref = reference(task, state, actions)
    sim = BatchSim(task, n, nthread=2, chunk_size=2, engine=engine)
    got = batched(sim, state, actions)
    assert np.abs(got[0] - ref[0]).max() <= 1e-10
    assert np.abs(got - ref).max() <= 1e-8
    assert not sim.diverged.any()
    sim.close()


def test_batch_engine_is_bit_identical_over_long_horizons():
    # It carries the solver warm start per episode, so no drift at all.
    task = cheetah()
    n = 3
    rng = np.random.default_rng(4)
    state = task.initial_batch(rng, n)
    actions = rng.uniform(-1, 1, size=(60, n, task.act_dim))
    ref = reference(task, state, actions)
    got = batched(BatchSim(task, n, nthread=2, engine="batch"), state, actions)
    np.testing.assert_array_equal(got, ref)


def test_sampler_cost_matches_single_mjdata_replay():
    # sample() end to end: the costs come from the same states mj_step gives.
    import torch

    from mjrl.normalizer import ObsNormalizer
    from mjrl.policies import GaussianMLP
    from mjrl.rollout import sample

    task = cheetah()
    n, H = 4, 8
    torch.manual_seed(0)
    policy = GaussianMLP(task.obs_dim, task.act_dim)
    sim = BatchSim(task, n, nthread=2)
    traj = sample(policy, sim, ObsNormalizer(task.obs_dim), np.random.default_rng(5),
                  torch.Generator().manual_seed(1), horizon=H)
    state = task.initial_batch(np.random.default_rng(5), n)
    ref = reference(task, state, traj.act.double().numpy())
    x_before = np.concatenate([state.qpos[None, :, 0], ref[:-1, :, 0]])
    reward = (ref[:, :, 0] - x_before) / task.dt - 0.1 * (traj.act.double().numpy()**2).sum(-1)
    np.testing.assert_allclose(traj.cost.numpy(), -reward, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(traj.qpos[1:], ref[:, :, :task.model.nq], atol=1e-8)
    assert traj.cost.dtype == torch.float32 and traj.obs.dtype == torch.float32
