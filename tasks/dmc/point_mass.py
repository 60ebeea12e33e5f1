"""dm_control point_mass easy.

A 0.3 kg mass on two damped slides in the plane, pushed by two motors, the
target (radius 0.015) at the origin. Reward after the step::

    r = tol(|p|, bounds=(0, 0.015), margin=0.015)
        * (4 + mean_k tol(u_k, margin=1, quadratic, value_at_margin=0)) / 5

(``|p|``: the distance from the mass to the target, MuJoCo's geom positions in
closed form; gaussian sigmoid; ``tol(u, 1, quadratic, 0) = max(0, 1 - u^2)``.)
Initial state: each slide ~ U(-0.29, 0.29) (its range), at rest. Observation
(position, velocity) = ``(qpos, qvel)``. Control step 0.02 s, 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror, tolerance_mean


class DmcPointMassEasy(DmcMirror):
    domain, task_name = "point_mass", "easy"
    observation_keys = (("position", 2), ("velocity", 2))
    xml = "point_mass.xml"
    description = "dm_control point_mass easy mirror (cost = 1 - reward)"

    def __init__(self):
        m = self.model
        self.target_pos = m.geom_pos[self.geom("target")]
        self.mass_pos = m.body_pos[self.body("pointmass")]
        self.target_size = float(m.geom_size[self.geom("target"), 0])

    def initialize_episode(self, data, random):
        self.randomize_joints(data, random)

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos, state.qvel], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        mass = np.stack([self.mass_pos[0] + state.qpos[:, 0], self.mass_pos[1] + state.qpos[:, 1],
                         np.full(state.n, self.mass_pos[2])], axis=1)
        distance = np.linalg.norm(self.target_pos - mass, axis=1)
        near_target = tolerance(distance, bounds=(0, self.target_size), margin=self.target_size)
        small_control = (tolerance_mean(action, margin=1, value_at_margin=0,
                                        sigmoid="quadratic") + 4) / 5
        return near_target * small_control


MIRRORS = [DmcPointMassEasy]
