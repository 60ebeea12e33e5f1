"""dm_control reacher: easy and hard.

A two-link planar arm (shoulder q1 unlimited, wrist q2 in +-160 deg; links
0.12 m) whose fingertip (radius 0.01) must touch a target of radius s
(easy 0.05, hard 0.015). The fingertip is at
``0.12 (cos q1, sin q1) + 0.12 (cos q12, sin q12)``, ``q12 = q1 + q2`` (closed
form, equal to MuJoCo's to rounding). Reward after the step::

    r = tol(|target - fingertip|, bounds=(0, s + 0.01))      (1 when touching, else 0)

Initial state: q1 ~ U(-pi, pi), q2 ~ U(-160, 160) deg, at rest; the target at
``radius (sin a, cos a)`` with ``a ~ U(0, 2 pi)``, ``radius ~ U(0.05, 0.2)``,
held by the goal joints (target_x, target_y). Observation (position, to_target,
velocity) = ``(q1, q2, target - fingertip, q1_dot, q2_dot)``. Control step
0.02 s, 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror


class DmcReacher(DmcMirror):
    domain = "reacher"
    observation_keys = (("position", 2), ("to_target", 2), ("velocity", 2))
    xml = "reacher.xml"
    goal_joints = ("target_x", "target_y")
    target_size = 0.05

    def __init__(self):
        m = self.model
        m.geom_size[self.geom("target"), 0] = self.target_size  # dm_control's per-task size
        self.l1 = float(m.body_pos[self.body("hand"), 0])
        self.l2 = float(m.body_pos[self.body("finger"), 0])
        self.radii = float(m.geom_size[[self.geom("target"), self.geom("finger")], 0].sum())
        self.goal = self.goal_qpos_index()

    def initialize_episode(self, data, random):
        self.randomize_joints(data, random)
        angle = random.uniform(0, 2 * np.pi)
        radius = random.uniform(.05, .20)
        data.qpos[self.goal] = radius * np.sin(angle), radius * np.cos(angle)

    def to_target(self, state: State) -> np.ndarray:
        q1, q12 = state.qpos[:, 0], state.qpos[:, 0] + state.qpos[:, 1]
        finger = np.stack([self.l1 * np.cos(q1) + self.l2 * np.cos(q12),
                           self.l1 * np.sin(q1) + self.l2 * np.sin(q12)], axis=1)
        return state.qpos[:, self.goal] - finger

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos[:, :2], self.to_target(state), state.qvel[:, :2]],
                              axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        return tolerance(np.linalg.norm(self.to_target(state), axis=1), bounds=(0, self.radii))


class DmcReacherEasy(DmcReacher):
    task_name = "easy"
    target_size = 0.05
    description = "dm_control reacher easy mirror (cost = 1 - sparse reward)"


class DmcReacherHard(DmcReacher):
    task_name = "hard"
    target_size = 0.015
    description = "dm_control reacher hard mirror (cost = 1 - sparse reward)"


MIRRORS = [DmcReacherEasy, DmcReacherHard]
