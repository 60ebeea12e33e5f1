"""dm_control pendulum swingup.

Reward after the step (sparse): ``r = tol(cos theta, bounds=(cos 8 deg, 1))``,
1 when the pole is within 8 degrees of upright, else 0 (``cos theta`` is the
pole's ``xmat`` zz, computed as ``cos(qpos)``, equal to 2e-16).
Initial state: ``theta ~ U(-pi, pi)``, ``theta_dot = 0``. Observation
``(cos theta, sin theta, theta_dot)`` (orientation, velocity). Control step
0.02 s, 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror


class DmcPendulumSwingup(DmcMirror):
    domain, task_name = "pendulum", "swingup"
    observation_keys = (("orientation", 2), ("velocity", 1))
    xml = "pendulum.xml"
    description = "dm_control pendulum swingup mirror (cost = 1 - sparse reward)"
    cos_bound = np.cos(np.deg2rad(8))

    def initialize_episode(self, data, random):
        data.qpos[0] = random.uniform(-np.pi, np.pi)

    def observe(self, state: State) -> np.ndarray:
        theta = state.qpos[:, 0]
        return np.stack([np.cos(theta), np.sin(theta), state.qvel[:, 0]], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        return tolerance(np.cos(state.qpos[:, 0]), bounds=(self.cos_bound, 1.0))


MIRRORS = [DmcPendulumSwingup]
