"""dm_control acrobot: swingup and swingup_sparse.

Two unit links on hinges (shoulder q1, elbow q2, about y; 0 = up), the elbow
actuated. The tip is at ``(0, 0, 2) + (sin q1, 0, cos q1) + (sin q12, 0, cos q12)``
with ``q12 = q1 + q2``, the target at ``(0, 0, 4)`` with radius 0.2. Reward after the step::

    d = |target - tip|,   r = tol(d, bounds=(0, 0.2), margin=1)    (swingup, gaussian)
                          r = tol(d, bounds=(0, 0.2))              (swingup_sparse: 1 or 0)

Observation (orientations, velocity) = ``(sin q1, sin q12, cos q1, cos q12, q1_dot,
q2_dot)``: the links' ``xmat`` xz and zz entries, computed in closed form (equal
to dm_control's to rounding). Initial state ``(q1, q2) ~ U(-pi, pi)``, at rest.
Control step 0.01 s (one RK4 step), 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror


class DmcAcrobot(DmcMirror):
    domain = "acrobot"
    observation_keys = (("orientations", 4), ("velocity", 2))
    xml = "acrobot.xml"
    sparse = False

    def initialize_episode(self, data, random):
        data.qpos[self.qpos_index("shoulder", "elbow")] = random.uniform(-np.pi, np.pi, 2)

    def observe(self, state: State) -> np.ndarray:
        q1, q12 = state.qpos[:, 0], state.qpos[:, 0] + state.qpos[:, 1]
        return np.stack([np.sin(q1), np.sin(q12), np.cos(q1), np.cos(q12),
                         state.qvel[:, 0], state.qvel[:, 1]], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        m = self.model
        q1, q12 = state.qpos[:, 0], state.qpos[:, 0] + state.qpos[:, 1]
        target = m.site_pos[self.site("target")]
        tip_x = np.sin(q1) + np.sin(q12)
        tip_z = 2.0 + np.cos(q1) + np.cos(q12)
        distance = np.linalg.norm(np.stack([target[0] - tip_x, np.zeros_like(tip_x),
                                            target[2] - tip_z], axis=1), axis=1)
        radius = float(m.site_size[self.site("target"), 0])
        return tolerance(distance, bounds=(0, radius), margin=0 if self.sparse else 1)


class DmcAcrobotSwingup(DmcAcrobot):
    task_name = "swingup"
    description = "dm_control acrobot swingup mirror (cost = 1 - reward)"


class DmcAcrobotSwingupSparse(DmcAcrobot):
    task_name = "swingup_sparse"
    sparse = True
    description = "dm_control acrobot swingup_sparse mirror (cost = 1 - sparse reward)"


MIRRORS = [DmcAcrobotSwingup, DmcAcrobotSwingupSparse]
