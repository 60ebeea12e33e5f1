"""dm_control ball_in_cup catch.

A cup on two actuated slides (x, z) with a ball tied to it by a 0.3 m string.
Reward after the step (sparse): 1 if the ball is inside the cup's target box,
``|target_xz - ball_xz| < (0.05, 0.05) - 0.025`` in both coordinates (target
box half-sizes minus the ball radius), else 0. The target site is at
``(cup_x, 0.6 + cup_z - 0.05)``, the ball at ``(ball_x, 0.2 + ball_z)``
(closed-form slide kinematics, MuJoCo's own arithmetic).
Initial state: dm_control's rejection sampling: ``ball_x ~ U(-0.2, 0.2)``,
``ball_z ~ U(0.2, 0.5)`` until nothing touches; the cup at rest at 0.
Observation (position, velocity) = ``(qpos, qvel)``, 8 numbers. Control step
0.02 s (10 physics steps), 1000 steps.
"""

from __future__ import annotations

import numpy as np

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror


class DmcBallInCupCatch(DmcMirror):
    domain, task_name = "ball_in_cup", "catch"
    observation_keys = (("position", 4), ("velocity", 4))
    xml = "ball_in_cup.xml"
    frame_skip = 10
    description = "dm_control ball_in_cup catch mirror (cost = 1 - sparse reward)"

    def __init__(self):
        m = self.model
        self.cup_xz = self.qpos_index("cup_x", "cup_z")
        self.ball_xz = self.qpos_index("ball_x", "ball_z")
        self.cup_pos = m.body_pos[self.body("cup")][[0, 2]]
        self.ball_pos = m.body_pos[self.body("ball")][[0, 2]]
        self.target_offset = m.site_pos[self.site("target")][[0, 2]]
        self.inside = m.site_size[self.site("target")][[0, 2]] - m.geom_size[self.geom("ball"), 0]

    def initialize_episode(self, data, random):
        def draw(d):
            d.qpos[self.ball_xz[0]] = random.uniform(-.2, .2)
            d.qpos[self.ball_xz[1]] = random.uniform(.2, .5)

        self.collision_free(data, draw)

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos, state.qvel], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        target = (self.cup_pos + state.qpos[:, self.cup_xz]) + self.target_offset
        ball = self.ball_pos + state.qpos[:, self.ball_xz]
        return np.all(np.abs(target - ball) < self.inside, axis=1).astype(np.float64)


MIRRORS = [DmcBallInCupCatch]
