"""dm_control walker: stand, walk and run.

The planar walker. At the new state, with ``z`` the torso body's height, ``up``
its ``xmat`` zz and ``v`` the torso subtree's x velocity
(``torso_subtreelinvel``), and speed s (walk 1, run 8)::

    stand_reward = (3 tol(z, bounds=(1.2, inf), margin=0.6) + (1 + up)/2) / 4
    stand:      r = stand_reward
    walk, run:  r = stand_reward * (5 tol(v, bounds=(s, inf), margin=s/2, linear,
                                          value_at_margin=0.5) + 1) / 6

Observation, 24 numbers: every body's ``xmat`` xx and xz entries (orientations),
``z`` (height) and ``qvel``. Initial state: dm_control's
``randomize_limited_and_rotational_joints`` (rooty ~ U(-pi, pi), each leg joint
~ U(range), the slides untouched; no collision check), at rest. Control step
0.025 s (10 physics steps), 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror

STAND_HEIGHT = 1.2


class DmcWalker(DmcMirror):
    domain = "walker"
    observation_keys = (("orientations", 14), ("height", 0), ("velocity", 9))
    xml = "walker.xml"
    frame_skip = 10
    data_fields = ("xpos", "xmat", "sensordata")
    move_speed = 0.0

    def __init__(self):
        self.torso = self.body("torso")
        self.speed = self.sensor_index("torso_subtreelinvel")[0]

    def initialize_episode(self, data, random):
        self.randomize_joints(data, random)

    def observe(self, state: State) -> np.ndarray:
        orientations = state.data("xmat")[:, 1:][:, :, [0, 2]].reshape(state.n, -1)
        return np.concatenate([orientations, state.data("xpos")[:, self.torso, 2:3],
                               state.qvel], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        standing = tolerance(state.data("xpos")[:, self.torso, 2],
                             bounds=(STAND_HEIGHT, float("inf")), margin=STAND_HEIGHT / 2)
        upright = (1 + state.data("xmat")[:, self.torso, 8]) / 2
        stand_reward = (3 * standing + upright) / 4
        if self.move_speed == 0:
            return stand_reward
        move_reward = tolerance(state.data("sensordata")[:, self.speed],
                                bounds=(self.move_speed, float("inf")),
                                margin=self.move_speed / 2, value_at_margin=0.5,
                                sigmoid="linear")
        return stand_reward * (5 * move_reward + 1) / 6


class DmcWalkerStand(DmcWalker):
    task_name = "stand"
    description = "dm_control walker stand mirror (cost = 1 - reward)"


class DmcWalkerWalk(DmcWalker):
    task_name = "walk"
    move_speed = 1.0
    description = "dm_control walker walk mirror (cost = 1 - reward)"


class DmcWalkerRun(DmcWalker):
    task_name = "run"
    move_speed = 8.0
    description = "dm_control walker run mirror (cost = 1 - reward)"


MIRRORS = [DmcWalkerStand, DmcWalkerWalk, DmcWalkerRun]
