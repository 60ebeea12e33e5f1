"""Task.data_fields (mjrl.physics_data): the fields BatchSim hands the hooks equal
those of one MjData stepped by mj_step, for both engines, lanes and held episodes.

The references are written out here, independently of mjrl.physics_data:
"last_substep" is mj_step (frame skip times) followed by mj_rnePostConstraint,
as gymnasium's MujocoEnv does; "new_state" is mj_step followed by mj_step1, as
dm_control's Physics.step leaves MjData.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest
import torch

from mjrl.errors import PluginError
from mjrl.normalizer import ObsNormalizer
from mjrl.rollout import sample
from mjrl.sim import BatchSim
from mjrl.task import State, Task

ANT_XML = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "ant.xml"
EXACT = 1e-12

# A box sliding on a floor (contacts) pushed by a slider, an arm on a hinge, and
# sensors of every stage: framepos (position), velocimeter (velocity),
# accelerometer and touch (acceleration).
SENSOR_XML = """
<mujoco>
  <option timestep="0.005"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="box" pos="0 0 0.2">
      <freejoint/>
      <geom type="box" size="0.1 0.1 0.1" mass="1"/>
      <site name="box_site" pos="0.1 0 0"/>
    </body>
    <body name="arm" pos="0 1 0.5">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.05"/>
      <site name="tip" pos="0.5 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="hinge" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
  <sensor>
    <framepos objtype="site" objname="tip"/>
    <velocimeter site="tip"/>
    <accelerometer site="box_site"/>
    <touch site="box_site"/>
  </sensor>
</mujoco>
"""


class AntFields(Task):
    """gymnasium's Ant model (RK4, contacts) reading fields as gymnasium does."""

    name = "ant-fields"
    xml = str(ANT_XML)
    frame_skip = 5
    horizon = 20
    data_fields = ("xpos", "xipos", "cinert", "cvel", "qfrc_actuator", "cfrc_ext")
    data_stage = "last_substep"

    def __init__(self):
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_step(m, d, nstep=300)  # standing on its four feet
        self.standing = d.qpos.copy()

    def initial_state(self, rng, n):
        return np.tile(self.standing, (n, 1)), 0.1 * rng.standard_normal((n, self.model.nv))

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos[:, 2:], state.qvel,
                               state.data("cfrc_ext")[:, 1:].reshape(state.n, -1),
                               state.data("cvel")[:, 1:].reshape(state.n, -1)], axis=1)

    def transition_cost(self, state, action, next_state):
        dx = next_state.data("xpos")[:, 1, 0] - state.data("xpos")[:, 1, 0]
        return -dx / self.dt + 5e-4 * np.square(next_state.data("cfrc_ext")).sum((1, 2))


class AntNativeFields(AntFields):
    """No lazily evaluated field: replayed in a mujoco.batch.Batch."""

    name = "ant-native-fields"
    data_fields = ("xpos", "xipos", "cinert", "cvel", "qfrc_actuator", "qfrc_constraint",
                   "ncon")

    def observe(self, state):
        return np.concatenate([state.qpos, state.data("cvel").reshape(state.n, -1)], axis=1)

    def transition_cost(self, state, action, next_state):
        return np.zeros(state.n)


class SensorFields(Task):
    name = "sensor-fields"
    xml = SENSOR_XML
    frame_skip = 3
    horizon = 20
    data_fields = ("xpos", "xmat", "subtree_com", "site_xpos", "cvel", "sensordata")
    data_stage = "new_state"

    def __init__(self):
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_step(m, d, nstep=400)  # the box resting on the floor
        self.resting = d.qpos.copy()

    def initial_state(self, rng, n):
        m = self.model
        qpos = np.tile(self.resting, (n, 1))
        qpos[:, 7] = rng.uniform(-1, 1, n)
        qvel = np.zeros((n, m.nv))
        qvel[:, 0] = rng.uniform(-0.3, 0.3, n)  # sliding
        qvel[:, 6] = rng.uniform(-2, 2, n)
        return qpos, qvel

    def observe(self, state):
        return state.data("site_xpos").reshape(state.n, -1)

    def transition_cost(self, state, action, next_state):
        return np.zeros(state.n)


class SensorLazyFields(SensorFields):
    name = "sensor-lazy-fields"
    data_fields = ("subtree_linvel", "subtree_angmom", "xpos", "sensordata")


class SensorLastSubstep(SensorFields):
    name = "sensor-last-substep"
    data_stage = "last_substep"
    data_fields = ("xpos", "cfrc_ext", "cacc", "cfrc_int", "subtree_linvel", "sensordata",
                   "qacc")


class ForcedAnt(AntFields):
    """Generalized forces per substep (the process-noise path of both engines)."""

    name = "forced-ant"

    def applied_force(self, n, substeps):
        k = np.arange(n * substeps * self.model.nv, dtype=float)
        return 3.0 * np.sin(k).reshape(n, substeps, self.model.nv)


def reference(task, state: State, actions: np.ndarray, forces=None, models=None):
    """Fields after each control step from one MjData per episode (mj_step)."""
    names, m0 = task.data_fields, task.model
    n, steps = actions.shape[1], actions.shape[0]
    out = {name: np.zeros((steps, n, *np.shape(getattr(mujoco.MjData(m0), name))))
           for name in names}
    qpos = np.zeros((steps, n, m0.nq))
    ncon = np.zeros((steps, n), dtype=int)
    for i in range(n):
        m = m0 if models is None else models[i]
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = state.qpos[i], state.qvel[i]
        for h in range(steps):
            d.ctrl[:] = actions[h, i]
            for k in range(task.frame_skip):
                if forces is not None:
                    d.qfrc_applied[:] = forces[h][i, k]
                mujoco.mj_step(m, d)
            ncon[h, i] = d.ncon
            qpos[h, i] = d.qpos
            probe = mujoco.MjData(m)  # the fields, read without disturbing d
            mujoco.mj_copyData(probe, m, d)
            if task.data_stage == "last_substep":
                mujoco.mj_rnePostConstraint(m, probe)
            else:
                mujoco.mj_step1(m, probe)
            if {"subtree_linvel", "subtree_angmom"} & set(names):
                mujoco.mj_subtreeVel(m, probe)
            for name in names:
                out[name][h, i] = getattr(probe, name)
    return out, qpos, ncon


def run_sim(task, n, engine, steps, seed=0, hold=None, models=None, nthread=2, scale=0.3):
    sim = BatchSim(task, n, nthread=nthread, engine=engine, models=models)
    try:
        start = sim.reset(np.random.default_rng(seed))
        rng = np.random.default_rng(seed + 1)
        actions = rng.uniform(-scale, scale, (steps, n, task.act_dim))
        got = {name: [] for name in task.data_fields}
        qpos, forces = [], []
        for h in range(steps):
            if type(task).applied_force is not Task.applied_force:
                forces.append(task.applied_force(n, task.frame_skip))
            state = sim.step(actions[h], hold=None if hold is None else hold[h])
            for name in task.data_fields:
                got[name].append(state.data(name))
            qpos.append(state.qpos)
        assert not sim.diverged.any()
        return start, actions, {k: np.array(v) for k, v in got.items()}, np.array(qpos), \
            (forces or None)
    finally:
        sim.close()


def largest(got, ref) -> dict:
    return {k: float(np.max(np.abs(got[k] - ref[k]), initial=0.0)) for k in ref}


@pytest.mark.parametrize("engine", ["batch", "rollout"])
@pytest.mark.parametrize("cls", [AntFields, AntNativeFields, ForcedAnt])
def test_last_substep_fields_equal_mj_step_and_rne_post_constraint(engine, cls):
    task = cls()
    start, actions, got, qpos, forces = run_sim(task, 6, engine, steps=8)
    ref, ref_qpos, ncon = reference(task, start, actions, forces)
    assert (ncon > 0).any(axis=1).all(), "contacts in every compared step"
    diffs = largest(got, ref)
    print(f"{task.name} {engine}: largest differences {diffs}")
    if engine == "batch":  # the same mj_step calls on the same integration states
        for name in task.data_fields:
            np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
    else:  # the solver starts cold each control step (the rollout engine)
        for name, d in diffs.items():
            assert d <= EXACT * max(1.0, np.abs(ref[name]).max()), (name, d)
    np.testing.assert_allclose(qpos, ref_qpos, rtol=0, atol=1e-12)


@pytest.mark.parametrize("engine", ["batch", "rollout"])
@pytest.mark.parametrize("cls", [SensorFields, SensorLazyFields, SensorLastSubstep])
def test_fields_and_sensors_at_each_stage(engine, cls):
    """new_state: recomputed at the new state (position and velocity sensors
    current, acceleration sensors from the last substep); last_substep: as mj_step."""
    task = cls()
    start, actions, got, _, _ = run_sim(task, 4, engine, steps=6, scale=1.2)
    ref, _, ncon = reference(task, start, actions)
    assert (ncon > 0).any(axis=1).all() and (ncon > 0).mean() > 0.5, "contacts"
    diffs = largest(got, ref)
    print(f"{task.name} {engine}: largest differences {diffs}")
    for name, d in diffs.items():
        assert d <= EXACT, (name, d)
    # the position and velocity sensors moved with the arm and are current
    assert np.ptp(got["sensordata"][:, :, :3]) > 0.01


def test_initial_states_are_mj_forward_on_a_reset_data():
    task = AntFields()
    state = task.initial_batch(np.random.default_rng(4), 3)
    for i in range(3):
        d = mujoco.MjData(task.model)
        d.qpos[:], d.qvel[:] = state.qpos[i], state.qvel[i]
        mujoco.mj_forward(task.model, d)
        for name in task.data_fields:
            np.testing.assert_array_equal(state.data(name)[i], getattr(d, name), err_msg=name)
    assert state.data("cfrc_ext").shape == (3, task.model.nbody, 6)
    assert not state.data("cfrc_ext").any()  # gymnasium's reset: rnePost not called
    # a State without fields gets them computed by set_state
    bare = State(qpos=state.qpos, qvel=state.qvel, act=state.act, sensordata=state.sensordata,
                 time=state.time, step=0)
    sim = BatchSim(task, 3, nthread=1)
    again = sim.set_state(bare)
    sim.close()
    for name in task.data_fields:
        np.testing.assert_array_equal(again.data(name), state.data(name))


@pytest.mark.parametrize("engine", ["batch", "rollout"])
def test_held_episodes_keep_their_fields_and_the_rest_step_as_in_the_whole_batch(engine):
    task = AntFields()
    n, steps = 5, 4
    hold = np.zeros((steps, n), dtype=bool)
    hold[1:, 1] = hold[2:, 3] = True
    _, _, whole, _, _ = run_sim(task, n, engine, steps)
    _, _, held, _, _ = run_sim(task, n, engine, steps, hold=hold)
    for name in task.data_fields:
        for h in range(steps):
            running = ~hold[: h + 1].any(0)
            np.testing.assert_array_equal(held[name][h][running], whole[name][h][running])
        np.testing.assert_array_equal(held[name][1:, 1], np.repeat(held[name][:1, 1], 3, 0))
        np.testing.assert_array_equal(held[name][2:, 3], np.repeat(held[name][1:2, 3], 2, 0))


def test_per_episode_models():
    task = AntFields()
    models = []
    for i in range(3):
        m = mujoco.MjModel.from_xml_path(str(ANT_XML))
        m.body_mass[1:] *= 1.0 + 0.3 * i
        models.append(m)
    for engine in ("batch", "rollout"):
        start, actions, got, _, _ = run_sim(task, 3, engine, 4, models=models)
        ref, _, _ = reference(task, start, actions, models=models)
        for name, d in largest(got, ref).items():
            assert d <= EXACT * max(1.0, np.abs(ref[name]).max()), (engine, name, d)
    assert not np.allclose(got["qfrc_actuator"][-1, 0], got["qfrc_actuator"][-1, 2])


def _policy(task):
    torch.manual_seed(0)
    from mjrl.policies import GaussianMLP

    return GaussianMLP(task.obs_dim, task.act_dim, hidden=(16,))


def test_lanes_sample_the_same_episodes_bit_for_bit():
    task = AntFields()
    policy = _policy(task)
    norm = ObsNormalizer(task.obs_dim, enabled=False)
    runs = []
    for lanes in (1, 2):
        sim = BatchSim(task, 64, nthread=2, lanes=lanes)
        traj = sample(policy, sim, norm, np.random.default_rng(3),
                      torch.Generator().manual_seed(4), horizon=6)
        runs.append((traj, sim.state()))
        sim.close()
    (a, sa), (b, sb) = runs
    np.testing.assert_array_equal(a.raw_obs.numpy(), b.raw_obs.numpy())
    np.testing.assert_array_equal(a.cost.numpy(), b.cost.numpy())
    assert np.abs(a.raw_obs[:, :, 27:105].numpy()).max() > 0  # contact forces were seen
    for name in task.data_fields:  # the lanes' fields gathered into the batch
        np.testing.assert_array_equal(sa.data(name), sb.data(name))


@pytest.mark.parametrize("engine", ["batch", "rollout"])
def test_a_diverged_episode_keeps_its_fields(engine):
    task = AntFields()
    sim = BatchSim(task, 3, nthread=1, engine=engine)
    state = sim.reset(np.random.default_rng(0))
    before = {k: v.copy() for k, v in state.fields.items()}
    state.qvel[1] = 1e12  # beyond mjMAXVAL: diverged at once
    sim.set_state(state)
    after = sim.step(np.zeros((3, task.act_dim)))
    assert sim.diverged.tolist() == [False, True, False]
    for name in task.data_fields:
        np.testing.assert_array_equal(after.data(name)[1], sim._data_fields.current[name][1])
        assert np.isfinite(after.data(name)).all()
    assert not np.array_equal(after.data("cvel")[0], before["cvel"][0])
    sim.close()


def test_undeclared_and_invalid_fields_are_one_clear_error():
    state = AntFields().initial_batch(np.random.default_rng(0), 1)
    with pytest.raises(PluginError, match="not among the task's data_fields"):
        state.data("xmat")

    def task_with(fields, stage="last_substep"):
        return type("T", (AntFields,), {"name": "t", "data_fields": fields,
                                        "data_stage": stage})()

    for fields, stage, match in [(("xpos", "nope"), "last_substep", "not an MjData field"),
                                 (("qpos",), "last_substep", "part of the state"),
                                 (("cfrc_ext",), "new_state", "acceleration stage"),
                                 (("xpos", "xpos"), "last_substep", "twice"),
                                 (("xpos",), "later", "data_stage")]:
        with pytest.raises(PluginError, match=match):
            task_with(fields, stage).validate()
    assert task_with(("xpos", "cvel", "cfrc_ext")).validate()


def test_tasks_without_fields_have_none():
    from mjrl import registry

    task = registry.make("hopper")
    sim = BatchSim(task, 2, nthread=1)
    state = sim.reset(np.random.default_rng(0))
    assert sim._data_fields is None and state.fields == {}
    assert sim.step(np.zeros((2, task.act_dim))).fields == {}
    sim.close()


def test_seeded_initial_states_and_task_options_carry_the_fields():
    from mjrl.seeding import EpisodeSeeds
    from mjrl.task_options import with_options

    task = AntFields()
    seeds = EpisodeSeeds(0, 0, 0, 3)
    start = seeds.initial_states(task)  # per-episode resets, joined
    assert start.data("cfrc_ext").shape == (3, task.model.nbody, 6)
    again = task.initial_batch(np.random.default_rng(seeds.sequences()[1].spawn(2)[0]), 1)
    np.testing.assert_array_equal(start.data("cvel")[1], again.data("cvel")[0])
    wrapped = with_options(task, obs_noise=0.1, randomize={"mass": 0.2})
    assert wrapped.data_fields == task.data_fields and wrapped.data_stage == "last_substep"
    state = wrapped.initial_batch(np.random.default_rng(0), 2)
    assert state.data("cinert").shape == (2, task.model.nbody, 10)
    sim = BatchSim(wrapped, 2, nthread=1, engine="batch")
    sim.set_state(state)
    nxt = sim.step(np.zeros((2, task.act_dim)))
    sim.close()
    for i in range(2):  # each episode on its own randomized model
        m = state.models[i]
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = state.qpos[i], state.qvel[i]
        mujoco.mj_step(m, d, nstep=task.frame_skip)
        mujoco.mj_rnePostConstraint(m, d)
        np.testing.assert_array_equal(nxt.data("cinert")[i], d.cinert)
        np.testing.assert_array_equal(nxt.data("cfrc_ext")[i], d.cfrc_ext)
