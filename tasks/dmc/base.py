"""What every dm_control suite mirror shares: time limit, score, dm_control's resets.

A mirror ``dmc-<domain>-<task>`` (dm_control's names, underscores kept, so
``dmc-ball_in_cup-catch`` mirrors ``suite.load("ball_in_cup", "catch")`` and
the adapter ``dmc:ball_in_cup-catch``) has

* the suite's MJCF (`mjrl.tasks.dmc.mjcf`), its control time step (``frame_skip`` =
  the suite's ``n_sub_steps``) and its time limit: 1000 control steps for every
  benchmarking task, never terminating (no suite task sets a discount of 0);
* the observation of ``task.get_observation`` flattened in its OrderedDict order;
* cost c = 1 - r with r in [0, 1] dm_control's reward at the state after the
  step, computed with dm_control's own ``rewards.tolerance``;
* benchmark score = dm_control's return, ``sum_h r_h = length - episode cost``.

Kinematics at the new state: dm_control's ``Physics.step`` ends with
``mj_step1``, so body poses, site positions and the position- and
velocity-stage sensors (framepos, jointpos/jointvel, subtreelinvel,
velocimeter, gyro) are those of the new state. Mirrors whose observation needs
them declare ``data_fields`` and read them with ``state.data(name)`` (evaluated
at the new state, `Task.data_stage` ``"new_state"``). The acceleration-stage
touch sensors are left by dm_control as computed in the last physics
substep's forward pass, which is what `mjrl.sim.BatchSim` returns in
``state.sensordata``, so mirrors read those from ``state.sensor``. Planar
chains of one or two hinges (pendulum, cart-pole, acrobot, reacher) and slide
joints (point mass, ball-in-cup) use their exact closed-form kinematics of
``qpos`` instead; they agree with MuJoCo's to rounding (~1e-16).

Initial states: ``initial_state(rng, n)`` runs dm_control's own
``initialize_episode`` for each episode in turn, on a scratch ``MjData`` and with
dm_control's legacy draws (``numpy.random.RandomState`` methods: ``uniform``,
``randn``, ``rand``, ``choice``) taken from ``rng``'s bit stream, rejection
sampling of collision-free poses included. So the distribution is dm_control's
exactly, and with ``rng = dm_control_generator(k)`` episode i of one call is
the i-th reset of ``suite.load(domain, task, task_kwargs={"random": k})``, bit
for bit (tests/test_mirrors_dmc_suite.py). A target that dm_control keeps in
the model is drawn into the goal joints' ``qpos`` instead.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjrl.task import State, Task

HINGE, SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
BALL, FREE = int(mujoco.mjtJoint.mjJNT_BALL), int(mujoco.mjtJoint.mjJNT_FREE)


def dm_control_generator(seed: int) -> np.random.Generator:
    """The Generator over the bit stream of ``numpy.random.RandomState(seed)``,
    the stream dm_control's ``task_kwargs={"random": seed}`` draws from."""
    return np.random.Generator(np.random.RandomState(seed)._bit_generator)


def legacy_random(rng: np.random.Generator) -> np.random.RandomState:
    """A RandomState drawing from (and advancing) ``rng``'s bit generator."""
    return np.random.RandomState(rng.bit_generator)


class DmcMirror(Task):
    """A dm_control suite task. Subclasses set ``domain``, ``task_name`` and the
    Task attributes, and implement ``initialize_episode``, ``observe`` and ``reward``."""

    domain: str = ""
    task_name: str = ""
    # the suite's observation keys in order, with their sizes (0: a scalar)
    observation_keys: tuple[tuple[str, int], ...] = ()
    horizon = 1000
    frame_skip = 1
    discount = 0.99

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.domain and cls.task_name:
            cls.name = f"dmc-{cls.domain}-{cls.task_name}"
            cls.benchmark = f"dm_control {cls.domain}-{cls.task_name}"

    def observation_names(self) -> list[str] | None:
        """dm_control's names: ``key`` for a scalar entry of the observation dict,
        ``key[i]`` for entry i of an array (flattened), in the suite's order."""
        if not self.observation_keys:
            return None
        return [name for key, size in self.observation_keys
                for name in ([key] if size == 0 else [f"{key}[{i}]" for i in range(size)])]

    # --- names -> indices -------------------------------------------------------
    def body(self, name: str) -> int:
        return self._id(mujoco.mjtObj.mjOBJ_BODY, name)

    def geom(self, name: str) -> int:
        return self._id(mujoco.mjtObj.mjOBJ_GEOM, name)

    def site(self, name: str) -> int:
        return self._id(mujoco.mjtObj.mjOBJ_SITE, name)

    def joint(self, name: str) -> int:
        return self._id(mujoco.mjtObj.mjOBJ_JOINT, name)

    def qpos_index(self, *joints: str) -> np.ndarray:
        m = self.model
        return np.array([m.jnt_qposadr[self.joint(j)] for j in joints], dtype=int)

    def qvel_index(self, *joints: str) -> np.ndarray:
        m = self.model
        return np.array([m.jnt_dofadr[self.joint(j)] for j in joints], dtype=int)

    def sensor_index(self, *sensors: str) -> np.ndarray:
        """Indices into sensordata of the named sensors' values, in order."""
        m = self.model
        out = []
        for s in sensors:
            i = self._id(mujoco.mjtObj.mjOBJ_SENSOR, s)
            out.extend(range(m.sensor_adr[i], m.sensor_adr[i] + m.sensor_dim[i]))
        return np.array(out, dtype=int)

    def _id(self, kind, name: str) -> int:
        i = mujoco.mj_name2id(self.model, kind, name)
        if i < 0:
            raise KeyError(f"{self.name}: no {kind.name[6:].lower()} named {name!r}")
        return int(i)

    @property
    def suite_nq(self) -> int:
        """dm_control's qpos size: the model's, without the goal joints."""
        return int(self.model.nq - len(self.goal_qpos_index()))

    @property
    def suite_nv(self) -> int:
        return int(self.model.nv - len(self.goal_dofs()))

    def goal_qpos_index(self) -> np.ndarray:
        return self.qpos_index(*self.goal_joints) if self.goal_joints else np.zeros(0, int)

    # --- the problem ---------------------------------------------------------------
    def initial_state(self, rng: np.random.Generator, n: int):
        m = self.model
        random = legacy_random(rng)
        data = mujoco.MjData(m)
        qpos, qvel = np.empty((n, m.nq)), np.empty((n, m.nv))
        for i in range(n):
            mujoco.mj_resetData(m, data)  # dm_control's Physics.reset(), then forward
            mujoco.mj_forward(m, data)
            self.initialize_episode(data, random)
            qpos[i], qvel[i] = data.qpos, data.qvel
        return qpos, qvel

    def initialize_episode(self, data: mujoco.MjData, random: np.random.RandomState) -> None:
        """dm_control's ``initialize_episode`` on ``data`` (reset to ``qpos0``, zero
        velocity, forward pass done), drawing from ``random`` in dm_control's order."""
        raise NotImplementedError

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        """dm_control's reward at ``state`` (after the step) for ``action``, ``[N]``."""
        raise NotImplementedError

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        return 1.0 - self.reward(next_state, np.asarray(action, dtype=np.float64))

    def benchmark_return(self, episode_cost: np.ndarray, episode_length: np.ndarray) -> np.ndarray:
        """dm_control's episode return, ``sum_h (1 - c_h) = length - cost``, ``[N]``."""
        return np.asarray(episode_length, dtype=np.float64) - np.asarray(episode_cost)

    # --- dm_control's reset helpers, on one MjData ---------------------------------------
    def after_reset(self, data: mujoco.MjData) -> None:
        """dm_control's ``Physics.after_reset``: the forward pass at the set pose.

        dm_control runs it with actuation disabled; every control is 0 during a
        reset, so the positions, velocities and contacts it computes are the same."""
        mujoco.mj_forward(self.model, data)

    def randomize_joints(self, data: mujoco.MjData, random: np.random.RandomState) -> None:
        """dm_control's ``randomizers.randomize_limited_and_rotational_joints``
        (the goal joints are not the suite's, so they are left alone): limited
        hinges and slides ~ U(range), unlimited hinges ~ U(-pi, pi), ball joints
        uniform on the (limited) rotations, free joints' quaternion
        ``rand(4) / |rand(4)|`` (dm_control's choice), their position untouched."""
        m = self.model
        goal = {self.joint(j) for j in self.goal_joints}
        for j in range(m.njnt):
            if j in goal:
                continue
            kind, adr = int(m.jnt_type[j]), int(m.jnt_qposadr[j])
            low, high = m.jnt_range[j]
            if m.jnt_limited[j]:
                if kind in (HINGE, SLIDE):
                    data.qpos[adr] = random.uniform(low, high)
                elif kind == BALL:
                    axis = random.randn(3)
                    axis /= np.linalg.norm(axis)
                    quat = np.zeros(4)
                    mujoco.mju_axisAngle2Quat(quat, axis, random.rand() * high)
                    data.qpos[adr:adr + 4] = quat
            elif kind == HINGE:
                data.qpos[adr] = random.uniform(-np.pi, np.pi)
            elif kind == BALL:
                quat = random.randn(4)
                data.qpos[adr:adr + 4] = quat / np.linalg.norm(quat)
            elif kind == FREE:
                quat = random.rand(4)
                data.qpos[adr + 3:adr + 7] = quat / np.linalg.norm(quat)

    def collision_free(self, data: mujoco.MjData, draw, max_attempts: int | None = None) -> None:
        """Repeat ``draw(data)`` until the pose has no contact (dm_control's loop:
        draw, ``after_reset``, ``ncon == 0``), at most ``max_attempts`` times."""
        attempts = 0
        while True:
            draw(data)
            self.after_reset(data)
            attempts += 1
            if data.ncon == 0:
                return
            if max_attempts is not None and attempts >= max_attempts:
                raise RuntimeError(f"{self.name}: could not find a collision-free state "
                                   f"after {max_attempts} attempts")


def tolerance_mean(values: np.ndarray, **kwargs) -> np.ndarray:
    """``rewards.tolerance(values, ...).mean()`` per episode: ``values`` ``[N, k]`` -> ``[N]``."""
    from dm_control.utils.rewards import tolerance

    return tolerance(values, **kwargs).mean(axis=1)
