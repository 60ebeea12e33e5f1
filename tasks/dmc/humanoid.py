"""dm_control humanoid: stand, walk and run.

The 21-joint humanoid on a free joint. At the new state, with ``z_head`` the head
body's height, ``up`` the torso ``xmat`` zz, ``v`` the torso subtree's linear
velocity (``torso_subtreelinvel``), u the raw action and speed s (walk 1, run 10)::

    stand_reward = tol(z_head, bounds=(1.4, inf), margin=0.35)
                   * tol(up, bounds=(0.9, inf), margin=1.9, linear, value_at_margin=0)
    small_control = (4 + mean_k tol(u_k, margin=1, quadratic, value_at_margin=0)) / 5
    stand:      r = small_control * stand_reward * mean_{k=x,y} tol(v_k, margin=2)
    walk, run:  r = small_control * stand_reward
                    * (5 tol(|v_xy|, bounds=(s, inf), margin=s, linear, value_at_margin=0) + 1) / 6

(gaussian sigmoid where none is named). Observation, 67 numbers: joint angles
``qpos[7:]``, ``z_head``, the hands' and feet's positions in the torso frame
(left hand, left foot, right hand, right foot), the torso's ``xmat`` z row
(zx, zy, zz), ``v`` and ``qvel``. Initial state: dm_control's rejection
sampling: every hinge ~ U(range), the root quaternion ``rand(4)`` normalized
(its position the suite's), redrawn until nothing touches; at rest. Control step
0.025 s (5 physics steps), 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror, tolerance_mean

STAND_HEIGHT = 1.4
LIMBS = ("left_hand", "left_foot", "right_hand", "right_foot")


class DmcHumanoid(DmcMirror):
    domain = "humanoid"
    observation_keys = (("joint_angles", 21), ("head_height", 0), ("extremities", 12),
                        ("torso_vertical", 3), ("com_velocity", 3), ("velocity", 27))
    xml = "humanoid.xml"
    frame_skip = 5
    data_fields = ("xpos", "xmat", "sensordata")
    move_speed = 0.0

    def __init__(self):
        self.torso, self.head = self.body("torso"), self.body("head")
        self.limbs = np.array([self.body(b) for b in LIMBS])
        self.com_velocity = self.sensor_index("torso_subtreelinvel")

    def initialize_episode(self, data, random):
        self.collision_free(data, lambda d: self.randomize_joints(d, random))

    def extremities(self, xpos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
        torso_frame = xmat[:, self.torso].reshape(-1, 3, 3)
        torso_to_limb = xpos[:, self.limbs] - xpos[:, self.torso, None]
        return np.matmul(torso_to_limb, torso_frame).reshape(len(xpos), -1)

    def observe(self, state: State) -> np.ndarray:
        xpos, xmat = state.data("xpos"), state.data("xmat")
        return np.concatenate([state.qpos[:, 7:], xpos[:, self.head, 2:3],
                               self.extremities(xpos, xmat), xmat[:, self.torso, 6:9],
                               state.data("sensordata")[:, self.com_velocity], state.qvel],
                              axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        xpos, xmat = state.data("xpos"), state.data("xmat")
        standing = tolerance(xpos[:, self.head, 2], bounds=(STAND_HEIGHT, float("inf")),
                             margin=STAND_HEIGHT / 4)
        upright = tolerance(xmat[:, self.torso, 8], bounds=(0.9, float("inf")),
                            sigmoid="linear", margin=1.9, value_at_margin=0)
        stand_reward = standing * upright
        small_control = tolerance_mean(action, margin=1, value_at_margin=0, sigmoid="quadratic")
        small_control = (4 + small_control) / 5
        horizontal_velocity = state.data("sensordata")[:, self.com_velocity[:2]]
        if self.move_speed == 0:
            dont_move = tolerance_mean(horizontal_velocity, margin=2)
            return small_control * stand_reward * dont_move
        move = tolerance(np.linalg.norm(horizontal_velocity, axis=1),
                         bounds=(self.move_speed, float("inf")), margin=self.move_speed,
                         value_at_margin=0, sigmoid="linear")
        move = (5 * move + 1) / 6
        return small_control * stand_reward * move


class DmcHumanoidStand(DmcHumanoid):
    task_name = "stand"
    description = "dm_control humanoid stand mirror (cost = 1 - reward)"


class DmcHumanoidWalk(DmcHumanoid):
    task_name = "walk"
    move_speed = 1.0
    description = "dm_control humanoid walk mirror (cost = 1 - reward)"


class DmcHumanoidRun(DmcHumanoid):
    task_name = "run"
    move_speed = 10.0
    description = "dm_control humanoid run mirror (cost = 1 - reward)"


MIRRORS = [DmcHumanoidStand, DmcHumanoidWalk, DmcHumanoidRun]
