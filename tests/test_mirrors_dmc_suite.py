"""The dm_control suite mirrors (tasks/dmc) against ``dm_control.suite.load``, task by task.

* The MJCF files are what tasks/dmc/mjcf.py builds from the installed suite, and
  the compiled models have the suite's parameters, body by body and joint by joint.
* Initial states are dm_control's seed for seed: ``initial_state(dm_control_generator(k), n)``
  gives the n first resets of ``suite.load(..., task_kwargs={"random": k})``.
* Transitions: states along a random trajectory of the genuine env (each set with
  ``physics.reset_context()``), plus variants that reach the goal (the sparse
  rewards' other value), are stepped once by both sides with the same actions
  (some beyond the control range: the rewards see the raw action). Observations
  before and after, reward, discount (always 1) and the new state must agree.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dm_control import suite

from mjrl import registry
from mjrl.sim import BatchSim
from mjrl.task import forward_states
from mjrl.tasks.dmc import DMC_MIRRORS, mjcf
from mjrl.tasks.dmc.base import dm_control_generator

TOL = 1e-9
NAMES = [cls.name for cls in DMC_MIRRORS]
TRAJECTORY_STEPS = 30


def flat(obs) -> np.ndarray:
    return np.concatenate([np.asarray(v, float).ravel() for v in obs.values()])


def load(task, seed: int = 0):
    return suite.load(task.domain, task.task_name, task_kwargs={"random": seed})


def max_abs(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b))) if a.size else 0.0


# --- where dm_control keeps the target, and the mirror's goal joints ---------------

def suite_goal(task, physics) -> np.ndarray:
    """dm_control's per-episode target as the mirror's goal qpos."""
    m = physics.named.model
    if task.domain == "reacher":
        return m.geom_pos["target"][:2].copy()
    if task.domain == "finger":
        return m.site_pos["target"][[0, 2]].copy()
    if task.domain == "fish":
        return m.geom_pos["target"].copy()
    if task.domain == "swimmer":
        return m.geom_pos["target"][:2].copy()
    if task.domain == "manipulator":
        pos, quat = m.body_pos["target_ball"], m.body_quat["target_ball"]
        return np.array([pos[0], pos[2], 2 * np.arctan2(quat[2], quat[0])])
    return np.zeros(0)


def set_suite_goal(task, physics, goal) -> None:
    """Put dm_control's target where the goal qpos says, as its initialize_episode does."""
    m = physics.named.model
    if task.domain in ("reacher", "swimmer"):
        m.geom_pos["target", ["x", "y"]] = goal
        if task.domain == "swimmer":
            m.light_pos["target_light", ["x", "y"]] = goal
    elif task.domain == "finger":
        m.site_pos["target", ["x", "z"]] = goal
    elif task.domain == "fish":
        m.geom_pos["target"] = goal
    elif task.domain == "manipulator":
        m.body_pos["target_ball", ["x", "z"]] = goal[:2]
        m.body_quat["target_ball", ["qw", "qy"]] = np.cos(goal[2] / 2), np.sin(goal[2] / 2)


def assert_suite_target_is(task, physics, goal) -> None:
    """dm_control's target equals the goal qpos exactly (in dm_control's representation)."""
    m = physics.named.model
    if task.domain == "manipulator":
        np.testing.assert_array_equal(m.body_pos["target_ball"][[0, 2]], goal[:2])
        np.testing.assert_array_equal(m.body_quat["target_ball"][[0, 2]],
                                      [np.cos(goal[2] / 2), np.sin(goal[2] / 2)])
    else:
        np.testing.assert_array_equal(suite_goal(task, physics), goal)
    if task.domain == "swimmer":
        np.testing.assert_array_equal(m.light_pos["target_light"][:2], goal)


def reaching_variant(task, physics, qpos, qvel, goal):
    """The state (physics is at it) moved onto the task's goal, so that the sparse
    rewards take their other value; None for the tasks that need none."""
    d, name = physics.named.data, task.name
    qpos, qvel, goal = qpos.copy(), qvel.copy(), goal.copy()
    if task.domain == "reacher":  # the target under the fingertip
        goal = d.geom_xpos["finger"][:2] + 0.3 * task.target_size
    elif name == "dmc-finger-spin":
        qvel[task.qvel_index("hinge")] = -20.0
    elif task.domain == "finger":  # the target at the spinner's tip
        goal = d.site_xpos["tip"][[0, 2]].copy()
    elif name == "dmc-fish-swim":  # the target at the mouth
        goal = d.geom_xpos["mouth"].copy()
    elif name == "dmc-fish-upright":  # upright
        qpos[task.root_quat] = (1, 0, 0, 0)
    elif name == "dmc-cheetah-run":  # running
        qvel[0] += 8.0
    elif task.domain == "hopper":  # standing up straight, moving forward
        qpos[1:], qvel[0] = 0.0, qvel[0] + 3.0
    elif task.domain == "swimmer":  # the target at the nose
        goal = d.geom_xpos["nose"][:2] + 0.05
    elif task.domain == "manipulator":  # the target on the ball
        goal = np.array([d.xpos["ball"][0], d.xpos["ball"][2], qpos[task.object_qpos[2]]])
    elif name == "dmc-point_mass-easy":  # at the target
        qpos[:] = np.clip(qpos, -0.01, 0.01)
    elif task.domain == "ball_in_cup":  # the ball in the cup, moving with it
        qpos[task.ball_xz] = d.site_xpos["target"][[0, 2]] - task.ball_pos
        qvel[task.ball_xz] = qvel[task.cup_xz]
    elif name == "dmc-pendulum-swingup":  # near upright
        qpos[0], qvel[0] = 0.02, np.clip(qvel[0], -0.5, 0.5)
    elif task.domain == "acrobot":  # the tip at the target
        qpos[:], qvel[:] = (0.01, -0.01), np.clip(qvel, -0.3, 0.3)
    elif name in ("dmc-cartpole-swingup", "dmc-cartpole-swingup_sparse"):  # near upright
        qpos[:], qvel[:] = (np.clip(qpos[0], -0.2, 0.2), 0.02), np.clip(qvel, -0.3, 0.3)
    elif name == "dmc-cartpole-balance_sparse":  # tilted beyond its bounds
        qpos[1] = 0.2
    else:
        return None
    return qpos, qvel, goal


# --- the models ---------------------------------------------------------------------------

def test_mjcf_files_are_generated_from_the_installed_suite():
    for name in mjcf.FILES:
        committed = (Path(mjcf.__file__).parent / name).read_text()
        assert committed == mjcf.generate(name), f"{name}: run python -m mjrl.tasks.dmc.mjcf"


def test_every_benchmarking_task_has_a_mirror_in_the_suites_order():
    assert NAMES == [f"dmc-{domain}-{task}" for domain, task in suite.BENCHMARKING]
    assert len(NAMES) == 28


FIELDS = {  # per object kind: the compiled parameters compared with the suite's
    "body": ("mass", "inertia", "pos", "quat", "ipos", "iquat", "gravcomp", "invweight0"),
    "jnt": ("type", "limited", "range", "pos", "axis", "stiffness", "solref", "solimp"),
    "geom": ("type", "size", "pos", "quat", "friction", "solref", "solimp", "contype",
             "conaffinity", "condim", "margin", "gap", "rgba", "matid"),
    "site": ("type", "size", "pos", "quat"),
    "actuator": ("gear", "ctrlrange", "ctrllimited", "gainprm", "biasprm", "dyntype",
                 "gaintype", "biastype", "acc0"),
    "tendon": ("stiffness", "damping", "range", "limited"),
    "sensor": ("type", "dim", "adr", "objtype"),
}
OBJECTS = {"body": "mjOBJ_BODY", "jnt": "mjOBJ_JOINT", "geom": "mjOBJ_GEOM", "site": "mjOBJ_SITE",
           "actuator": "mjOBJ_ACTUATOR", "tendon": "mjOBJ_TENDON", "sensor": "mjOBJ_SENSOR"}
DERIVED = ("invweight0", "acc0")
OPTIONS = ("timestep", "integrator", "gravity", "density", "viscosity", "cone", "solver",
           "iterations", "tolerance", "disableflags", "enableflags")


@pytest.mark.parametrize("name", NAMES)
def test_model_is_the_suites(name):
    """Every suite object has its parameters (after dm_control's per-task edits in
    initialize_episode); the mirror's only other objects are its goal body and joints."""
    import mujoco

    task = registry.make(name)
    env = load(task)
    env.reset()
    ref, m = env.physics.model.ptr, task.model
    for option in OPTIONS:
        np.testing.assert_array_equal(getattr(m.opt, option), getattr(ref.opt, option), option)
    goal_joints = set(task.goal_joints)
    for kind, fields in FIELDS.items():
        obj = getattr(mujoco.mjtObj, OBJECTS[kind])
        count = {"jnt": "njnt", "actuator": "nu"}.get(kind, f"n{kind}")
        mine = {mujoco.mj_id2name(m, obj, i): i for i in range(getattr(m, count))}
        theirs = {mujoco.mj_id2name(ref, obj, i): i for i in range(getattr(ref, count))}
        extra = set(mine) - set(theirs)
        assert extra <= goal_joints | {"target", "target_ball"}, (kind, extra)
        for field in fields:
            for key, i in theirs.items():
                if key == "target" and kind in ("geom", "site") and field == "pos":
                    continue  # dm_control's target position is the goal qpos here
                if key == "target_ball" and kind == "body" and field in ("pos", "quat", "mass",
                                                                          "inertia", "gravcomp",
                                                                          "ipos", "invweight0"):
                    continue  # the manipulator's target: a weightless body on goal joints
                a, b = getattr(m, f"{kind}_{field}")[mine[key]], getattr(ref, f"{kind}_{field}")[i]
                if field in DERIVED:  # computed at compile time from all the dofs' inertia
                    np.testing.assert_allclose(a, b, rtol=1e-14, err_msg=f"{kind} {key!r} {field}")
                else:
                    np.testing.assert_array_equal(a, b, err_msg=f"{kind} {key!r} {field}")
    for joint in theirs_joints(ref):
        j, jr = task.joint(joint), mujoco.mj_name2id(ref, mujoco.mjtObj.mjOBJ_JOINT, joint)
        dof, dof_ref = m.jnt_dofadr[j], ref.jnt_dofadr[jr]
        width = {0: 6, 1: 3}.get(int(ref.jnt_type[jr]), 1)
        for field in ("damping", "armature", "frictionloss", "invweight0"):
            np.testing.assert_allclose(getattr(m, f"dof_{field}")[dof:dof + width],
                                       getattr(ref, f"dof_{field}")[dof_ref:dof_ref + width],
                                       rtol=1e-14 if field in DERIVED else 0,
                                       err_msg=f"{joint} dof_{field}")
        qadr, qadr_ref = m.jnt_qposadr[j], ref.jnt_qposadr[jr]
        np.testing.assert_array_equal(m.qpos0[qadr], ref.qpos0[qadr_ref], err_msg=joint)
    # the suite's coordinates come first, in the suite's order; the goal's last
    assert (task.suite_nq, task.suite_nv) == (ref.nq, ref.nv)
    np.testing.assert_array_equal(m.qpos0[:ref.nq], ref.qpos0)
    assert ref.nsensordata == m.nsensordata and ref.nu == m.nu
    # the spec: time step, time limit, spaces
    assert task.dt == env.control_timestep() and task.frame_skip == env._n_sub_steps
    assert env._step_limit == task.horizon == 1000
    assert task.benchmark == f"dm_control {task.domain}-{task.task_name}"
    spec = env.action_spec()
    low, high = task.action_bounds
    np.testing.assert_array_equal(low, spec.minimum)
    np.testing.assert_array_equal(high, spec.maximum)
    assert task.obs_dim == sum(int(np.prod(s.shape)) for s in env.observation_spec().values())
    assert task.terminal(task.initial_batch(np.random.default_rng(0), 1)) is None


def theirs_joints(ref) -> list[str]:
    import mujoco

    return [mujoco.mj_id2name(ref, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(ref.njnt)]


# --- initial states ---------------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_initial_states_are_dm_controls_seed_for_seed(name):
    """Episode i of ``initial_state(dm_control_generator(k), n)`` is dm_control's i-th
    reset with ``random=k``: positions, velocities and target bit for bit, and the
    first observation."""
    task = registry.make(name)
    n, seed = 8, 17
    env = load(task, seed)
    state = task.initial_batch(dm_control_generator(seed), n)
    obs = task.observe(state)
    worst = 0.0
    for i in range(n):
        ts = env.reset()
        d = env.physics.data
        np.testing.assert_array_equal(state.qpos[i, :task.suite_nq], d.qpos)
        np.testing.assert_array_equal(state.qvel[i, :task.suite_nv], d.qvel)
        np.testing.assert_array_equal(state.qvel[i, task.suite_nv:], 0.0)
        assert_suite_target_is(task, env.physics, state.qpos[i, task.suite_nq:])
        worst = max(worst, max_abs(obs[i], flat(ts.observation)))
    print(f"{name}: initial observations max abs diff {worst:.1e}")
    assert worst <= TOL
    assert len({tuple(q) for q in state.qpos}) == n


# --- transitions --------------------------------------------------------------------------

def touch_sensors(model) -> np.ndarray:
    """Indices into sensordata of the model's touch sensors (acceleration stage)."""
    import mujoco

    touch = np.flatnonzero(model.sensor_type == mujoco.mjtSensor.mjSENS_TOUCH)
    return np.concatenate([np.arange(model.sensor_adr[i], model.sensor_adr[i] + 1)
                           for i in touch]) if len(touch) else np.zeros(0, int)


def reference(task, seed: int, steps: int, touching: int = 3, max_steps: int = 1500):
    """States along random trajectories of the genuine env (and their goal-reaching
    variants), each set with reset_context and stepped once; both sides' inputs and
    dm_control's outputs. The first ``steps`` states, plus, for a model with touch
    sensors, ``touching`` later ones whose step ends in contact (rare at random)."""
    env = load(task, seed)
    env.reset()
    physics = env.physics
    rng = np.random.default_rng(seed)
    spec = env.action_spec()
    touch = touch_sensors(physics.model.ptr)
    goal = suite_goal(task, physics)
    starts, touched, needed = [], 0, touching if len(touch) else 0
    for k in range(max_steps):
        if k and k % 50 == 0:  # a new episode now and then, for other poses and targets
            env.reset()
            goal = suite_goal(task, physics)
        start = (physics.data.qpos.copy(), physics.data.qvel.copy(), goal,
                 rng.uniform(1.2 * spec.minimum, 1.2 * spec.maximum))
        env.step(start[3])
        contact = bool((physics.data.sensordata[touch] > 0).any())
        if k < steps or (contact and touched < touching):
            starts.append(start)
            touched += contact
        if k >= steps and touched >= needed:
            break
    assert touched >= needed, "too few states in contact"
    for q, v, g, a in list(starts):
        with physics.reset_context():
            physics.data.qpos[:], physics.data.qvel[:] = q, v
        variant = reaching_variant(task, physics, q, v, g)
        if variant is not None:
            starts.append((*variant, a))
    rec = {k: [] for k in ("qpos0", "qvel0", "action", "obs_before", "reward_before",
                           "obs_after", "reward", "discount", "qpos", "qvel")}
    for q, v, g, a in starts:
        set_suite_goal(task, physics, g)
        with physics.reset_context():
            physics.data.qpos[:], physics.data.qvel[:] = q, v
        rec["obs_before"].append(flat(env.task.get_observation(physics)))
        rec["reward_before"].append(env.task.get_reward(physics))  # ctrl = 0 after a reset
        ts = env.step(a)
        assert ts.mid()
        for key, value in [("qpos0", np.concatenate([q, g])),
                           ("qvel0", np.concatenate([v, np.zeros(len(g))])), ("action", a),
                           ("obs_after", flat(ts.observation)), ("reward", ts.reward),
                           ("discount", ts.discount), ("qpos", physics.data.qpos.copy()),
                           ("qvel", physics.data.qvel.copy())]:
            rec[key].append(value)
    env.close()
    return {k: np.array(v, dtype=float) for k, v in rec.items()}


def mirror_step(task, ref, engine: str):
    """The same states stepped once through BatchSim (one native call for all)."""
    qpos0, action = ref["qpos0"], ref["action"]
    state = forward_states(task.model, qpos0, ref["qvel0"], step=0)
    sim = BatchSim(task, len(qpos0), nthread=1, engine=engine)
    try:
        state = sim.set_state(state)
        nxt = sim.step(action)
        assert not sim.diverged.any()
        done = task.terminal(nxt)
        return {
            "obs_before": task.observe(state),
            "reward_before": task.reward(state, np.zeros_like(action)),
            "obs_after": task.observe(nxt),
            "reward": 1.0 - task.transition_cost(state, action, nxt),
            "discount": np.ones(len(qpos0)) if done is None else 1.0 - np.asarray(done),
            "qpos": nxt.qpos[:, :task.suite_nq],
            "qvel": nxt.qvel[:, :task.suite_nv],
            "goal_moved": max_abs(nxt.qpos[:, task.suite_nq:], qpos0[:, task.suite_nq:]),
        }
    finally:
        sim.close()


# the batch engine on tasks with contacts and with data fields
BATCH_ENGINE = ("dmc-ball_in_cup-catch", "dmc-finger-turn_hard", "dmc-hopper-hop",
                "dmc-humanoid-walk", "dmc-manipulator-bring_ball", "dmc-walker-run")
ENGINE_CASES = [(name, "rollout") for name in NAMES] + [
    (name, "batch") for name in BATCH_ENGINE if name in NAMES]


@pytest.mark.parametrize("name,engine", ENGINE_CASES)
def test_mirror_steps_as_dm_control(name, engine):
    task = registry.make(name)
    ref = reference(task, seed=5, steps=TRAJECTORY_STEPS)
    out = mirror_step(task, ref, engine)
    diffs = {k: max_abs(out[k], ref[k]) for k in ("obs_before", "reward_before", "obs_after",
                                                  "reward", "discount", "qpos", "qvel")}
    print(f"{name} [{engine}] ({len(ref['action'])} states, obs {task.obs_dim}): max abs diff "
          + ", ".join(f"{k} {d:.1e}" for k, d in diffs.items()))
    for key, d in diffs.items():
        assert d <= TOL, (key, d)
    assert out["goal_moved"] == 0.0
    rewards = np.concatenate([ref["reward_before"], ref["reward"]])
    print(f"  rewards from {rewards.min():.3g} to {rewards.max():.3g}")
    assert np.ptp(rewards) > 0.1, "the states must cover distinct rewards"
    assert (ref["discount"] == 1).all()
