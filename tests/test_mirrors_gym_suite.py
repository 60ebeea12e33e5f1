"""Mirror tests for the rest of gymnasium's v5 MuJoCo suite: Ant, Humanoid,
HumanoidStandup, InvertedPendulum, InvertedDoublePendulum, Reacher, Pusher.

Start states are collected along random-action trajectories of gymnasium's own
env (resetting when it terminates). From each, the genuine env and the mirror
(a `BatchSim` of all the states, each engine) take the same few random float64
actions, some beyond the ctrlrange, and agree step by step in observations,
rewards, each reward term gymnasium reports in ``info``, and terminations. The
constraint solver's warm start is part of the state: both sides start without
one (`BatchSim.set_state` starts the solver cold; the genuine env's is zeroed).
Contact dynamics are chaotic, so the runs from each state are kept short.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import mjrl
from mjrl import registry
from mjrl.sim import BatchSim
from mjrl.task import forward_states

SUITE = [("ant", "Ant-v5"), ("humanoid", "Humanoid-v5"),
         ("humanoid-standup", "HumanoidStandup-v5"),
         ("inverted-pendulum", "InvertedPendulum-v5"),
         ("inverted-double-pendulum", "InvertedDoublePendulum-v5"),
         ("gym-reacher", "Reacher-v5"), ("pusher", "Pusher-v5")]
GYM_XML = {"gym-reacher": "reacher.xml"}  # gymnasium's file name, where the copy differs
ON_THE_FLOOR = {"ant", "humanoid", "humanoid-standup"}  # contacts in every start state
TERMINATES = {"humanoid", "inverted-pendulum", "inverted-double-pendulum"}
HORIZON = {"gym-reacher": 50, "pusher": 100}
TASKS_DIR = Path(__file__).resolve().parents[1] / "tasks"
STATES, STEPS = 16, 4
# Largest difference allowed, relative to max(1, |value|) of each compared array.
# The batch engine steps as mj_step does; the rollout engine restarts the
# constraint solver each control step, and its replay of the last substep
# starts it cold, so with Humanoid's PGS solver (50 iterations, not converged)
# its contact forces differ from gymnasium's at the solver's precision.
TOL = {"batch": 1e-12, "rollout": {"humanoid": 3e-3, "humanoid-standup": 3e-3}}


def tolerance(engine: str, name: str) -> float:
    tol = TOL[engine]
    return tol if isinstance(tol, float) else tol.get(name, 1e-9)


def start_states(env_id: str, n: int, seed: int, on_the_floor: bool):
    """(qpos, qvel) of n states along random trajectories of gymnasium's env."""
    env = gym.make(env_id)
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    u.reset(seed=seed)
    qpos, qvel = [], []
    while len(qpos) < n:
        _, _, terminated, _, _ = u.step(rng.uniform(-1, 1, u.model.nu) * u.action_space.high)
        if terminated:
            u.reset()
        elif rng.random() < 0.3 and (u.data.ncon > 0 or not on_the_floor):
            qpos.append(u.data.qpos.copy())
            qvel.append(u.data.qvel.copy())
    env.close()
    return np.array(qpos), np.array(qvel)


def genuine(env_id: str, qpos, qvel, actions):
    """gymnasium's env stepped from each state: obs, reward, info terms, terminated, ncon."""
    env = gym.make(env_id)
    u = env.unwrapped
    u.reset(seed=0)
    out = {"obs": [], "reward": [], "terminated": [], "ncon0": [], "ncon": [], "terms": []}
    for q, v, acts in zip(qpos, qvel, actions.transpose(1, 0, 2), strict=True):
        u.data.qacc_warmstart[:] = 0
        u.set_state(q, v)
        out["ncon0"].append(u.data.ncon)
        rows = {"obs": [], "reward": [], "terminated": [], "ncon": [], "terms": []}
        for a in acts:
            obs, reward, terminated, _, info = u.step(a)
            rows["obs"].append(obs)
            rows["reward"].append(reward)
            rows["terminated"].append(terminated)
            rows["ncon"].append(u.data.ncon)
            rows["terms"].append({k: float(v) for k, v in info.items()
                                  if k.startswith("reward_") or k.endswith("_penalty")})
        for k, val in rows.items():
            out[k].append(val)
    env.close()
    terms = {k: np.array([[t[k] for t in ep] for ep in out["terms"]]).T
             for k in out["terms"][0][0]}
    res = {k: np.swapaxes(np.array(out[k]), 0, 1) for k in ("obs", "reward", "terminated",
                                                             "ncon")}
    return {**res, "terms": terms, "ncon0": np.array(out["ncon0"])}


def mirror(task, qpos, qvel, actions, engine: str):
    """The mirror stepped from the same states by BatchSim."""
    sim = BatchSim(task, len(qpos), nthread=2, engine=engine)
    try:
        state = sim.set_state(forward_states(task.model, qpos, qvel, step=0,
                                             data_fields=task.data_fields))
        out = {"obs": [], "reward": [], "terminated": [], "terms": []}
        for a in actions:
            nxt = sim.step(a)
            assert not sim.diverged.any()
            out["obs"].append(task.observe(nxt))
            out["reward"].append(-task.transition_cost(state, a, nxt))
            done = task.terminal(nxt)
            out["terminated"].append(np.zeros(len(a), bool) if done is None else done)
            out["terms"].append(task.reward_terms(state, a, nxt))
            state = nxt
    finally:
        sim.close()
    terms = {k: np.array([t[k] for t in out["terms"]]) for k in out["terms"][0]}
    return {**{k: np.array(out[k]) for k in ("obs", "reward", "terminated")}, "terms": terms}


def relative(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)), initial=0.0))


@pytest.fixture(scope="module", params=SUITE, ids=[name for name, _ in SUITE])
def compared(request):
    name, env_id = request.param
    task = registry.make(name)
    qpos, qvel = start_states(env_id, STATES, seed=5, on_the_floor=name in ON_THE_FLOOR)
    rng = np.random.default_rng(6)
    high = task.action_bounds[1]
    actions = rng.uniform(-1.2, 1.2, (STEPS, STATES, task.act_dim)) * high
    return name, task, genuine(env_id, qpos, qvel, actions), qpos, qvel, actions


@pytest.mark.parametrize("engine", ["batch", "rollout"])
def test_mirror_matches_gymnasium_step_for_step(compared, engine):
    name, task, ref, qpos, qvel, actions = compared
    got = mirror(task, qpos, qvel, actions, engine)
    diffs = {"obs": relative(got["obs"], ref["obs"]),
             "reward": relative(got["reward"], ref["reward"]),
             **{f"info {k}": relative(got["terms"][k], ref["terms"][k]) for k in ref["terms"]}}
    absolute = {k: float(np.max(np.abs(got[k] - ref[k]))) for k in ("obs", "reward")}
    print(f"\n{name} ({engine} engine), {STATES} states x {STEPS} steps: largest relative "
          f"differences {diffs}; absolute {absolute}; terminations "
          f"{int(ref['terminated'].sum())}, contacts at the starts {ref['ncon0'].min()}+")
    assert set(got["terms"]) == set(ref["terms"])
    for key, d in diffs.items():
        assert d <= tolerance(engine, name), (key, d)
    np.testing.assert_array_equal(got["terminated"], ref["terminated"])
    assert got["obs"].shape[-1] == task.obs_dim == ref["obs"].shape[-1]
    if name in ON_THE_FLOOR:  # on the floor in every start state, and at every step
        assert (ref["ncon0"] > 0).all() and (ref["ncon"] > 0).any(axis=1).all()
        assert np.abs(got["obs"][..., -78:]).max() > 0  # the contact forces observed
    if name in TERMINATES:
        assert ref["terminated"].any()
    assert np.ptp(ref["reward"]) > 0


@pytest.mark.parametrize("name,env_id", SUITE)
def test_mirror_spec_and_reset_equal_gymnasium(name, env_id):
    task = registry.make(name)
    env = gym.make(env_id)
    u = env.unwrapped
    xml = Path(u.fullpath)
    assert xml.name == GYM_XML.get(name, task.xml)
    assert (TASKS_DIR / task.xml).read_bytes() == xml.read_bytes(), "gymnasium's MJCF, verbatim"
    for field in ("body_mass", "body_inertia", "dof_invweight0", "actuator_acc0", "qpos0"):
        np.testing.assert_array_equal(getattr(task.model, field), getattr(u.model, field))
    assert task.frame_skip == u.frame_skip and task.dt == u.dt
    assert task.horizon == env.spec.max_episode_steps == HORIZON.get(name, 1000)
    assert task.benchmark == f"gymnasium {env_id}"
    assert task.obs_dim == u.observation_space.shape[0]
    low, high = task.action_bounds
    np.testing.assert_array_equal(low.astype(np.float32), u.action_space.low)  # float32 Box
    np.testing.assert_array_equal(high.astype(np.float32), u.action_space.high)
    # The exported single-episode env draws gymnasium's exact reset noise.
    mine = gym.make(mjrl.envs.gym_id(name))
    for seed in (0, 7, 123):
        o1, _ = mine.reset(seed=seed)
        o2, _ = u.reset(seed=seed)
        np.testing.assert_array_equal(o1, o2)
        episode = mine.unwrapped._episode
        np.testing.assert_array_equal(episode.state.qpos[0], u.data.qpos)
        np.testing.assert_array_equal(episode.state.qvel[0], u.data.qvel)
    # and its steps are gymnasium's along an episode (it samples on the rollout engine)
    rng = np.random.default_rng(1)
    tol = tolerance("rollout", name)
    for _ in range(20):
        a = rng.uniform(-1, 1, task.act_dim) * high
        o1, r1, t1, _, _ = mine.step(a)
        o2, r2, t2, _, _ = u.step(a)
        assert t1 == t2
        assert relative(r1, r2) <= tol and relative(o1, o2) <= tol
        if t2:
            break
    mine.close()
    env.close()


def test_the_suite_is_registered_for_gymnasium_and_dm_env():
    from mjrl.envs import DmEnv

    for name, _ in SUITE:
        env = gym.make(mjrl.envs.gym_id(name))
        assert env.spec.max_episode_steps == HORIZON.get(name, 1000)
        env.close()
        dm = DmEnv(name, seed=0)
        ts = dm.reset()
        assert ts.observation.shape == (registry.make(name).obs_dim,)
        ts = dm.step(np.zeros(dm.action_spec().shape))
        assert np.isfinite(ts.reward)
        dm.close()


@pytest.mark.parametrize("name", ["gym-reacher", "pusher"])
def test_rejection_sampled_resets_keep_gymnasiums_rule(name):
    """The goal (Reacher) and the cylinder (Pusher) are redrawn until accepted."""
    task = registry.make(name)
    state = task.initial_batch(np.random.default_rng(2), 4000)
    if name == "gym-reacher":
        goal = state.qpos[:, 2:]
        assert (np.linalg.norm(goal, axis=1) < 0.2).all() and goal.min() < -0.19
        np.testing.assert_array_equal(state.qvel[:, 2:], 0)
    else:
        cylinder = state.qpos[:, 7:9]
        assert (np.linalg.norm(cylinder, axis=1) > 0.17).all()
        assert cylinder[:, 0].min() >= -0.3 and cylinder[:, 0].max() <= 0
        np.testing.assert_array_equal(state.qpos[:, :7], np.tile(task.model.qpos0[:7], (4000, 1)))
        np.testing.assert_array_equal(state.qvel[:, 7:], 0)
