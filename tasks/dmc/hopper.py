"""dm_control hopper: stand and hop.

The planar one-legged hopper. With ``h`` = torso COM height minus foot COM
height (``xipos`` z at the new state), ``v`` = the torso subtree's x velocity
(``torso_subtreelinvel`` at the new state) and u the raw action, the reward
after the step is::

    standing = tol(h, bounds=(0.6, 2))                                   (1 or 0)
    stand:  r = standing * (4 + mean_k tol(u_k, margin=1, quadratic, value_at_margin=0)) / 5
    hop:    r = standing * tol(v, bounds=(2, inf), margin=1, linear, value_at_margin=0.5)

Observation: position ``qpos[1:]``, velocity ``qvel``, touch ``log1p`` of the toe
and heel touch sensors (as dm_control leaves them: from the last physics
substep's forward pass), 15 numbers. Initial state: dm_control's
``randomize_limited_and_rotational_joints`` (rooty ~ U(-pi, pi), each leg joint
~ U(range), the slides untouched; no collision check), at rest. Control step
0.02 s (4 physics steps), 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror, tolerance_mean

STAND_HEIGHT = 0.6
HOP_SPEED = 2


class DmcHopper(DmcMirror):
    domain = "hopper"
    observation_keys = (("position", 6), ("velocity", 7), ("touch", 2))
    xml = "hopper.xml"
    frame_skip = 4
    data_fields = ("xipos", "sensordata")
    hopping = False

    def __init__(self):
        self.torso, self.foot = self.body("torso"), self.body("foot")
        self.speed = self.sensor_index("torso_subtreelinvel")[0]
        self.touch = self.sensor_index("touch_toe", "touch_heel")

    def initialize_episode(self, data, random):
        self.randomize_joints(data, random)

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos[:, 1:], state.qvel,
                               np.log1p(state.sensordata[:, self.touch])], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        xipos = state.data("xipos")
        height = xipos[:, self.torso, 2] - xipos[:, self.foot, 2]
        standing = tolerance(height, (STAND_HEIGHT, 2))
        if self.hopping:
            hopping = tolerance(state.data("sensordata")[:, self.speed],
                                bounds=(HOP_SPEED, float("inf")), margin=HOP_SPEED / 2,
                                value_at_margin=0.5, sigmoid="linear")
            return standing * hopping
        small_control = tolerance_mean(action, margin=1, value_at_margin=0, sigmoid="quadratic")
        return standing * ((small_control + 4) / 5)


class DmcHopperStand(DmcHopper):
    task_name = "stand"
    description = "dm_control hopper stand mirror (cost = 1 - reward)"


class DmcHopperHop(DmcHopper):
    task_name = "hop"
    hopping = True
    description = "dm_control hopper hop mirror (cost = 1 - reward)"


MIRRORS = [DmcHopperStand, DmcHopperHop]
