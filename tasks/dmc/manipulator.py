"""dm_control manipulator bring_ball.

A planar arm (root, shoulder, elbow, wrist and a two-finger hand; gravity in
the x-z plane) must bring a ball (on slides x, z and a hinge) to a target
ball. Reward after the step::

    r = tol(|ball site - target_ball site|, bounds=(0, 0.01), margin=0.02)   (gaussian)

Observation, 44 numbers: the 8 arm joints' ``(sin, cos)`` pairs, their
velocities, ``log1p`` of the 5 touch sensors (as dm_control leaves them: from
the last physics substep's forward pass), the 2-D poses ``(x, z, qw, qy)`` of
the hand, the ball and the target (``xpos``, ``xquat`` at the new state), and the
ball's velocities ``(x, z, y)``.
Initial state: dm_control's rejection sampling until nothing touches: arm
angles ~ U(range) (the root U(-pi, pi)), the finger set to the thumb; the
target at ``x ~ U(-0.4, 0.4)``, ``z ~ U(0.1, 0.4)``, angle ``~ U(-pi, pi)`` (the
goal joints); the ball in the hand (p = 0.1: at the grasp site, angle
``pi - atan2`` of its x axis), in the target (p = 0.1) or uniform (p = 0.8:
``x ~ U(-0.5, 0.5)``, ``z ~ U(0, 0.7)``, angle ``~ U(0, 2 pi)`` and
``x_dot ~ U(-5, 5)``, a velocity that stays for the next attempt, as in
dm_control). Control step 0.01 s (10 physics steps), 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror

CLOSE = .01
P_IN_HAND, P_IN_TARGET = .1, .1
ARM_JOINTS = ("arm_root", "arm_shoulder", "arm_elbow", "arm_wrist", "finger", "fingertip",
              "thumb", "thumbtip")
TOUCH_SENSORS = ("palm_touch", "finger_touch", "thumb_touch", "fingertip_touch",
                 "thumbtip_touch")
OBJECT_JOINTS = ("ball_x", "ball_z", "ball_y")


class DmcManipulatorBringBall(DmcMirror):
    domain, task_name = "manipulator", "bring_ball"
    observation_keys = (("arm_pos", 16), ("arm_vel", 8), ("touch", 5), ("hand_pos", 4),
                        ("object_pos", 4), ("object_vel", 3), ("target_pos", 4))
    xml = "manipulator.xml"
    frame_skip = 10
    goal_joints = ("target_x", "target_z", "target_y")
    data_fields = ("xpos", "xquat", "site_xpos")
    description = "dm_control manipulator bring_ball mirror (cost = 1 - reward)"

    def __init__(self):
        m = self.model
        self.goal = self.goal_qpos_index()
        self.arm_qpos, self.arm_qvel = self.qpos_index(*ARM_JOINTS), self.qvel_index(*ARM_JOINTS)
        self.object_qpos = self.qpos_index(*OBJECT_JOINTS)
        self.object_qvel = self.qvel_index(*OBJECT_JOINTS)
        self.finger, self.thumb = self.qpos_index("finger", "thumb")
        self.touch = self.sensor_index(*TOUCH_SENSORS)
        self.poses = np.array([self.body(b) for b in ("hand", "ball", "target_ball")])
        self.ball_site, self.target_site = self.site("ball"), self.site("target_ball")
        self.grasp = self.site("grasp")
        joints = [self.joint(j) for j in ARM_JOINTS]
        limited = m.jnt_limited[joints].astype(bool)
        self.lower = np.where(limited, m.jnt_range[joints, 0], -np.pi)
        self.upper = np.where(limited, m.jnt_range[joints, 1], np.pi)

    def initialize_episode(self, data, random):
        def draw(d):
            d.qpos[self.arm_qpos] = random.uniform(self.lower, self.upper)
            d.qpos[self.finger] = d.qpos[self.thumb]
            target_x = random.uniform(-.4, .4)
            target_z = random.uniform(.1, .4)
            target_angle = random.uniform(-np.pi, np.pi)
            d.qpos[self.goal] = target_x, target_z, target_angle
            init_type = random.choice(["in_hand", "in_target", "uniform"],
                                      p=[P_IN_HAND, P_IN_TARGET, 1 - P_IN_HAND - P_IN_TARGET])
            if init_type == "in_target":
                object_x, object_z, object_angle = target_x, target_z, target_angle
            elif init_type == "in_hand":
                self.after_reset(d)
                object_x, object_z = d.site_xpos[self.grasp][[0, 2]]
                grasp_direction = d.site_xmat[self.grasp][[0, 6]]  # xx, zx
                object_angle = np.pi - np.arctan2(grasp_direction[1], grasp_direction[0])
            else:
                object_x = random.uniform(-.5, .5)
                object_z = random.uniform(0, .7)
                object_angle = random.uniform(0, 2 * np.pi)
                d.qvel[self.object_qvel[0]] = random.uniform(-5, 5)
            d.qpos[self.object_qpos] = object_x, object_z, object_angle

        self.collision_free(data, draw)

    def observe(self, state: State) -> np.ndarray:
        q = state.qpos[:, self.arm_qpos]
        arm_pos = np.stack([np.sin(q), np.cos(q)], axis=2).reshape(state.n, -1)
        xpos, xquat = state.data("xpos")[:, self.poses], state.data("xquat")[:, self.poses]
        hand, ball, target = (np.concatenate([xpos[:, k][:, [0, 2]], xquat[:, k][:, [0, 2]]],
                                             axis=1) for k in range(3))
        return np.concatenate([arm_pos, state.qvel[:, self.arm_qvel],
                               np.log1p(state.sensordata[:, self.touch]), hand, ball,
                               state.qvel[:, self.object_qvel], target], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        site_xpos = state.data("site_xpos")
        distance = np.linalg.norm(site_xpos[:, self.ball_site] - site_xpos[:, self.target_site],
                                  axis=1)
        return tolerance(distance, (0, CLOSE), CLOSE * 2)


MIRRORS = [DmcManipulatorBringBall]
