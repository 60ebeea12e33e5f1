"""Mirror tests: each benchmark mirror against gymnasium's / dm_control's own env.

States are collected along random trajectories of the reference env, then both
sides start from each state exactly (``set_state`` / ``reset_context``; contact
dynamics are chaotic, so free-running trajectories would drift apart) and take
the same float64 action. The mirror is stepped through `BatchSim` on each
engine (one native call for the whole batch of states), as training samples it.
The gymnasium exports are also run against gymnasium for whole episodes.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import stats

import mjrl
from mjrl import registry
from mjrl.model import forward_states
from mjrl.normalizer import ObsNormalizer
from mjrl.rollout import sample
from mjrl.sim import BatchSim, make_sim

TOL = 1e-9
GYM_MIRRORS = [("half-cheetah", "HalfCheetah-v5"), ("hopper", "Hopper-v5"),
               ("walker2d", "Walker2d-v5"), ("swimmer", "Swimmer-v5")]
TASKS_DIR = Path(__file__).resolve().parents[1] / "tasks"


def step_mirror(task, qpos, qvel, action, engine="rollout"):
    """Step every state of the batch once through BatchSim; returns mirror outputs."""
    state = forward_states(task.model, qpos, qvel, step=0)
    sim = BatchSim(task, len(qpos), nthread=1, engine=engine)
    try:
        sim.set_state(state)
        nxt = sim.step(action)
        assert not sim.diverged.any()
        done = task.terminal(nxt)
        return {
            "obs_before": task.observe(state),
            "obs_after": task.observe(nxt),
            "cost": task.transition_cost(state, action, nxt),
            "terminated": np.zeros(len(qpos), bool) if done is None else np.asarray(done),
            "qpos": nxt.qpos,
            "qvel": nxt.qvel,
        }
    finally:
        sim.close()


def gym_reference(env_id: str, steps: int, seed: int):
    """States along a random trajectory of gymnasium's env, each stepped from set_state."""
    env = gym.make(env_id)
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    rec = {k: [] for k in ("qpos0", "qvel0", "action", "obs_before", "obs_after", "cost",
                           "terminated", "qpos", "qvel")}
    qpos, qvel = u.data.qpos.copy(), u.data.qvel.copy()
    for _ in range(steps):
        a = rng.uniform(-1.3, 1.3, size=u.model.nu)  # float64; some beyond ctrlrange
        u.set_state(qpos, qvel)
        obs_after, reward, terminated, _, _ = env.step(a)
        for key, val in [("qpos0", qpos), ("qvel0", qvel), ("action", a),
                         ("obs_before", obs), ("obs_after", obs_after), ("cost", -reward),
                         ("terminated", terminated), ("qpos", u.data.qpos.copy()),
                         ("qvel", u.data.qvel.copy())]:
            rec[key].append(val)
        if terminated:
            obs, _ = env.reset()
        else:
            obs = obs_after
        qpos, qvel = u.data.qpos.copy(), u.data.qvel.copy()
    env.close()
    return {k: np.array(v) for k, v in rec.items()}


def max_abs(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))))


@pytest.mark.parametrize("engine", ["rollout", "batch"])
@pytest.mark.parametrize("name,env_id", GYM_MIRRORS)
def test_gym_mirror_matches_gymnasium_step_for_step(name, env_id, engine):
    ref = gym_reference(env_id, steps=150, seed=3)
    task = registry.make(name)
    out = step_mirror(task, ref["qpos0"], ref["qvel0"], ref["action"], engine)
    diffs = {k: max_abs(out[k], ref[k]) for k in ("obs_before", "obs_after", "cost", "qpos",
                                                  "qvel")}
    print(f"{name} vs {env_id}: max abs diff {diffs}")
    for key, d in diffs.items():
        assert d <= TOL, (key, d)
    np.testing.assert_array_equal(out["terminated"], ref["terminated"])
    if name in ("hopper", "walker2d"):  # the comparison covered terminating steps
        assert 0 < ref["terminated"].sum() < len(ref["terminated"])
    assert np.ptp(ref["cost"]) > 0.1


@pytest.mark.parametrize("name,env_id", GYM_MIRRORS)
def test_gym_mirror_spec_and_reset_equal_gymnasium(name, env_id):
    task = registry.make(name)
    u = gym.make(env_id).unwrapped
    xml = Path(u.fullpath).read_bytes()
    if task.total_mass is not None:  # the deprecated attribute, applied after compiling
        xml = xml.replace(f' settotalmass="{task.total_mass:g}"'.encode(), b"", 1)
    assert (TASKS_DIR / task.xml).read_bytes() == xml, "MJCF must be gymnasium's, verbatim"
    for field in ("body_mass", "body_inertia", "dof_invweight0", "actuator_acc0"):
        np.testing.assert_array_equal(getattr(task.model, field), getattr(u.model, field))
    assert task.frame_skip == u.frame_skip and task.dt == u.dt
    assert task.horizon == gym.spec(env_id).max_episode_steps == 1000
    assert task.benchmark == f"gymnasium {env_id}"
    # The exported single-episode env draws gymnasium's exact reset noise.
    mine = gym.make(mjrl.envs.gym_id(name))
    for seed in (0, 7):
        o1, _ = mine.reset(seed=seed)
        o2, _ = u.reset(seed=seed)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(mine.unwrapped._episode.state.qvel[0], u.data.qvel)
    mine.close()


def test_mirror_models_load_without_mujoco_warnings(tmp_path, monkeypatch, capfd,
                                                   mujoco_own_log):
    """No deprecation warning at each load, and so no MUJOCO_LOG.TXT in the user's
    working directory (MuJoCo writes every warning there)."""
    monkeypatch.chdir(tmp_path)
    for name, _ in GYM_MIRRORS:
        assert registry.make(name).model.nbody > 1
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert registry.make("half-cheetah").model.body_mass.sum() == pytest.approx(14.0)


def test_gym_reset_noise_distribution_is_batched_and_seeded():
    task = registry.make("half-cheetah")
    a = task.initial_batch(np.random.default_rng(5), 4000)
    b = task.initial_batch(np.random.default_rng(5), 4000)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    assert np.abs(a.qpos - task.model.qpos0).max() <= 0.1
    np.testing.assert_allclose(a.qvel.std(0), 0.1, rtol=0.05)  # 0.1 N(0, 1), not uniform
    hop = registry.make("hopper").initial_batch(np.random.default_rng(5), 4000)
    np.testing.assert_allclose(hop.qpos.mean(0), [0, 1.25, 0, 0, 0, 0], atol=5e-4)
    np.testing.assert_allclose(hop.qvel.std(0), 5e-3 / np.sqrt(3), rtol=0.05)


class _Replay:
    """A stand-in policy that plays a fixed action sequence (one episode)."""

    def __init__(self, actions: np.ndarray):
        self.actions, self.h = actions, 0

    def act(self, obs, generator=None, deterministic=False):
        self.h += 1
        return torch.from_numpy(self.actions[self.h - 1][None]).float()


@pytest.mark.parametrize("name,env_id", [("hopper", "Hopper-v5"), ("walker2d", "Walker2d-v5")])
def test_sampling_path_reproduces_a_gymnasium_episode(name, env_id):
    """rollout.sample on the mirror, from gymnasium's reset(seed) state, until it falls.

    Free-running, so only short (falling) episodes stay equal; the costs are
    compared at float32 precision because Trajectories stores them as float32.
    """
    task = registry.make(name)
    H, seed = 100, 0
    actions = np.random.default_rng(seed).uniform(-1, 1, (H, task.act_dim))
    actions = actions.astype(np.float32).astype(np.float64)
    sim = make_sim(task, 1, nthread=1)
    traj = sample(_Replay(actions), sim, ObsNormalizer(task.obs_dim, enabled=False),
                  np.random.default_rng(seed), horizon=H)
    sim.close()
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    np.testing.assert_array_equal(traj.raw_obs[0, 0].numpy(), obs.astype(np.float32))
    costs = []
    for a in actions:
        _, reward, terminated, _, info = env.step(a)
        costs.append(-reward)
        if terminated:
            break
    assert terminated and info["reward_survive"] == 0.0  # v5: no healthy reward at the end
    length = int(traj.mask[:, 0].sum())
    assert bool(traj.terminated[0]) and length == len(costs) < H
    np.testing.assert_allclose(traj.cost[:length, 0].double().numpy(), costs, rtol=1e-6,
                               atol=1e-6)
    assert (traj.cost[length:, 0] == 0).all()


@pytest.mark.parametrize("name,env_id", GYM_MIRRORS)
def test_gym_export_replays_a_whole_gymnasium_episode(name, env_id):
    """`mjrl/<task>-v0` and gymnasium's env, reset with seed 0 and driven by the same
    feedback policy, give the same episode to the end (1000 steps, or the step the
    robot falls): the export steps the batch engine, which carries the solver's warm
    start as gymnasium's MjData does. (The rollout engine restarts the solver each
    control step; on half-cheetah the two episodes then part within a few steps.)"""
    mine, ref = gym.make(mjrl.envs.gym_id(name)), gym.make(env_id)
    gain = np.random.default_rng(1).normal(0, 0.5, (ref.action_space.shape[0],
                                                     ref.observation_space.shape[0]))
    o1, _ = mine.reset(seed=0)
    o2, _ = ref.reset(seed=0)
    returns, diff, steps = np.zeros(2), 0.0, 0
    for steps in range(1, 1001):
        a = np.tanh(gain @ o2)
        o1, r1, t1, tr1, _ = mine.step(a)
        o2, r2, t2, tr2, _ = ref.step(a)
        returns += r1, r2
        diff = max(diff, max_abs(o1, o2))
        assert (t1, tr1) == (t2, tr2), steps
        if t1 or tr1:
            break
    print(f"{name}: {steps} steps, returns {returns}, largest observation difference {diff}")
    assert diff <= TOL
    assert returns[0] == pytest.approx(returns[1], rel=1e-12, abs=1e-9)
    if name in ("half-cheetah", "swimmer"):
        assert steps == 1000 and tr2
    mine.close()
    ref.close()


def test_gym_benchmark_return_is_the_return():
    task = registry.make("hopper")
    np.testing.assert_array_equal(task.benchmark_return(np.array([-3.0, 2.0]), np.array([5, 9])),
                                  [3.0, -2.0])


# --- dm_control -------------------------------------------------------------------

DMC_MIRRORS = [("dmc-cartpole-swingup", "cartpole", "swingup"),
               ("dmc-pendulum-swingup", "pendulum", "swingup")]


def flat(obs) -> np.ndarray:
    return np.concatenate([np.asarray(v, float).ravel() for v in obs.values()])


def dmc_states(domain: str, rng: np.random.Generator, n: int):
    """Broad states: positions and velocities beyond what swing-up visits quickly."""
    if domain == "cartpole":
        qpos = np.stack([rng.uniform(-1.9, 1.9, n), rng.uniform(-np.pi, np.pi, n)], 1)
        return qpos, rng.normal(0, [1.0, 6.0], (n, 2))
    theta = np.where(rng.random(n) < 0.5, rng.uniform(-0.3, 0.3, n), rng.uniform(-4, 4, n))
    return theta[:, None], rng.normal(0, 2.0, (n, 1))


def dmc_reference(domain: str, task_name: str, qpos, qvel, action, seed: int):
    from dm_control import suite

    env = suite.load(domain, task_name, task_kwargs={"random": seed})
    env.reset()
    rec = {k: [] for k in ("obs_before", "obs_after", "cost", "qpos", "qvel")}
    for q, v, a in zip(qpos, qvel, action, strict=True):
        with env.physics.reset_context():
            env.physics.data.qpos[:] = q
            env.physics.data.qvel[:] = v
        rec["obs_before"].append(flat(env.task.get_observation(env.physics)))
        ts = env.step(a)
        assert ts.mid()
        rec["obs_after"].append(flat(ts.observation))
        rec["cost"].append(1.0 - ts.reward)
        rec["qpos"].append(env.physics.data.qpos.copy())
        rec["qvel"].append(env.physics.data.qvel.copy())
    env.close()
    return {k: np.array(v) for k, v in rec.items()}


@pytest.mark.parametrize("engine", ["rollout", "batch"])
@pytest.mark.parametrize("name,domain,task_name", DMC_MIRRORS)
def test_dmc_mirror_matches_dm_control(name, domain, task_name, engine):
    task = registry.make(name)
    rng = np.random.default_rng(11)
    # states along the mirror's own random-action trajectory, plus broad ones
    traj_q, traj_v = [], []
    state = task.initial_batch(rng, 1)
    sim = BatchSim(task, 1, nthread=1)
    sim.set_state(state)
    for _ in range(100):
        traj_q.append(state.qpos[0])
        traj_v.append(state.qvel[0])
        state = sim.step(rng.uniform(-1, 1, (1, task.act_dim)))
    sim.close()
    bq, bv = dmc_states(domain, rng, 100)
    qpos, qvel = np.concatenate([traj_q, bq]), np.concatenate([traj_v, bv])
    action = rng.uniform(-1.5, 1.5, (len(qpos), task.act_dim))
    ref = dmc_reference(domain, task_name, qpos, qvel, action, seed=0)
    out = step_mirror(task, qpos, qvel, action, engine)
    diffs = {k: max_abs(out[k], ref[k]) for k in ref}
    print(f"{name} vs dm_control {domain}-{task_name}: max abs diff {diffs}")
    for key, d in diffs.items():
        assert d <= TOL, (key, d)
    assert not out["terminated"].any()
    if domain == "pendulum":  # the sparse reward was seen both ways
        assert 0 < (ref["cost"] == 0).sum() < len(ref["cost"])


@pytest.mark.parametrize("name,domain,task_name", DMC_MIRRORS)
def test_dmc_mirror_model_time_limit_and_init(name, domain, task_name):
    from dm_control import suite

    task = registry.make(name)
    env = suite.load(domain, task_name, task_kwargs={"random": 1})
    ref_model, m = env.physics.model.ptr, task.model
    for attr in ("opt.timestep", "opt.integrator", "body_mass", "body_inertia", "body_pos",
                 "dof_damping", "jnt_range", "jnt_limited", "actuator_gear",
                 "actuator_ctrlrange", "geom_size", "geom_rgba", "qpos0"):
        a, b = ref_model, m
        for part in attr.split("."):
            a, b = getattr(a, part), getattr(b, part)
        np.testing.assert_array_equal(a, b, err_msg=attr)
    assert task.dt == env.control_timestep()
    assert task.benchmark == f"dm_control {domain}-{task_name}"
    # The episode is dm_control's time limit: LAST after exactly `horizon` steps.
    ts, steps = env.reset(), 0
    init = [np.concatenate([env.physics.data.qpos, env.physics.data.qvel])]
    while not ts.last():
        ts = env.step(np.zeros(task.act_dim))
        steps += 1
    assert steps == task.horizon == 1000
    # Initial-state distribution: dm_control's resets vs the mirror's samples.
    for _ in range(199):
        env.reset()
        init.append(np.concatenate([env.physics.data.qpos, env.physics.data.qvel]))
    init = np.array(init)
    mine = task.initial_batch(np.random.default_rng(3), 2000)
    mine = np.concatenate([mine.qpos, mine.qvel], 1)
    for j in range(init.shape[1]):
        if np.ptp(init[:, j]) == 0:
            np.testing.assert_array_equal(mine[:, j], init[0, j])
        else:
            assert stats.ks_2samp(init[:, j], mine[:, j]).pvalue > 1e-3, j
    env.close()


def test_dmc_benchmark_return_is_the_return():
    task = registry.make("dmc-pendulum-swingup")
    # 1000 steps at cost 1 except 250 at cost 0: dm_control return 250.
    assert task.benchmark_return(np.array([750.0]), np.array([1000]))[0] == 250.0


MIRROR_NAMES = [name for name, _ in GYM_MIRRORS] + [name for name, _, _ in DMC_MIRRORS]


@pytest.mark.parametrize("name", MIRROR_NAMES)
def test_mirror_random_actions_and_seeded_reset(name):
    task = registry.make(name)
    a = task.initial_batch(np.random.default_rng(9), 5)
    b = task.initial_batch(np.random.default_rng(9), 5)
    c = task.initial_batch(np.random.default_rng(10), 5)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.qvel, b.qvel)
    assert not np.allclose(a.qpos, c.qpos)
    sim = BatchSim(task, 5, nthread=1)
    state = sim.set_state(a)
    rng = np.random.default_rng(0)
    for _ in range(20):
        action = rng.uniform(-1, 1, (5, task.act_dim))
        nxt = sim.step(action)
        obs, cost = task.observe(nxt), task.transition_cost(state, action, nxt)
        assert obs.shape == (5, task.obs_dim) and cost.shape == (5,)
        assert np.isfinite(obs).all() and np.isfinite(cost).all()
        state = nxt
    sim.close()
