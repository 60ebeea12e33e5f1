"""dm_control swimmer: swimmer6 and swimmer15 (n = 6 or 15 links).

An n-link planar swimmer in a viscous fluid (density 3000) with n - 1 actuated
joints, and a target of radius 0.1. With ``nose_to_target`` = (target - nose) in
the head's frame (x, y), at the new state::

    r = tol(|nose_to_target|, bounds=(0, 0.1), margin=0.5, long_tail)
      = 1 / (9 (d / 0.5)^2 + 1) beyond the target (0.1 at the margin),

with d the distance from the target's edge. Observation: the n - 1 joint
angles, ``nose_to_target``, and for the head and each segment the local linear
x, y and angular z velocities of the velocimeter and gyro at the new state
(25 / 61 numbers). Initial state: dm_control's
``randomize_limited_and_rotational_joints`` (rootz ~ U(-pi, pi), each joint
~ U(range), the slides untouched), at rest; the target at ``U(-b, b)^2`` with
b = 0.3 with probability 0.2, else 2 (the goal joints). Control step 0.03 s
(15 physics steps), 1000 steps.
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror


class DmcSwimmer(DmcMirror):
    domain = "swimmer"
    frame_skip = 15
    goal_joints = ("target_x", "target_y")
    data_fields = ("geom_xpos", "xmat", "sensordata")

    def __init__(self):
        m = self.model
        self.goal = self.goal_qpos_index()
        self.target, self.nose, self.head = self.geom("target"), self.geom("nose"), \
            self.body("head")
        self.target_size = float(m.geom_size[self.target, 0])
        first = int(m.sensor_adr[self._id(mujoco.mjtObj.mjOBJ_SENSOR, "head_vel")])
        # dm_control's sensordata[12:]: (velocimeter, gyro) of the head, then of each segment
        self.velocities = (first + np.arange(m.nsensordata - first)).reshape(-1, 6)[:, [0, 1, 5]]

    def initialize_episode(self, data, random):
        self.randomize_joints(data, random)
        close_target = random.rand() < .2
        target_box = .3 if close_target else 2
        data.qpos[self.goal] = random.uniform(-target_box, target_box, size=2)

    def nose_to_target(self, state: State) -> np.ndarray:
        xpos = state.data("geom_xpos")
        head_frame = state.data("xmat")[:, self.head].reshape(-1, 3, 3)
        return np.matmul((xpos[:, self.target] - xpos[:, self.nose])[:, None, :],
                         head_frame)[:, 0, :2]

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos[:, 3:self.suite_nq], self.nose_to_target(state),
                               state.data("sensordata")[:, self.velocities.ravel()]], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        return tolerance(np.linalg.norm(self.nose_to_target(state), axis=1),
                         bounds=(0, self.target_size), margin=5 * self.target_size,
                         sigmoid="long_tail")


class DmcSwimmer6(DmcSwimmer):
    task_name = "swimmer6"
    observation_keys = (("joints", 5), ("to_target", 2), ("body_velocities", 18))
    xml = "swimmer6.xml"
    description = "dm_control swimmer6 mirror: 6-link swimmer to the target (cost = 1 - reward)"


class DmcSwimmer15(DmcSwimmer):
    task_name = "swimmer15"
    observation_keys = (("joints", 14), ("to_target", 2), ("body_velocities", 45))
    xml = "swimmer15.xml"
    description = "dm_control swimmer15 mirror: 15-link swimmer to the target (cost = 1 - reward)"


MIRRORS = [DmcSwimmer6, DmcSwimmer15]
