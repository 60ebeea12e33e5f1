"""dm_control cheetah run.

The planar cheetah (rootx, rootz, rooty and six actuated leg hinges). Reward
after the step::

    r = tol(v, bounds=(10, inf), margin=10, linear, value_at_margin=0) = min(1, max(0, v) / 10)

v = the torso subtree's linear x velocity (the ``torso_subtreelinvel`` sensor at
the new state). Initial state: each limited joint ~ U(range), then dm_control's
200 physics steps at zero control to let the body settle (time reset to 0).
Observation (position, velocity) = ``(qpos[1:], qvel)``, 17 numbers. Control
step 0.01 s, 1000 steps. The model's total mass is 14 kg (`Task.total_mass`).
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror

RUN_SPEED = 10


class DmcCheetahRun(DmcMirror):
    domain, task_name = "cheetah", "run"
    observation_keys = (("position", 8), ("velocity", 9))
    xml = "cheetah.xml"
    total_mass = 14.0
    data_fields = ("sensordata",)
    description = "dm_control cheetah run mirror (cost = 1 - reward)"

    def __init__(self):
        self.speed = self.sensor_index("torso_subtreelinvel")[0]

    def initialize_episode(self, data, random):
        m = self.model
        is_limited = m.jnt_limited == 1
        lower, upper = m.jnt_range[is_limited].T
        data.qpos[is_limited] = random.uniform(lower, upper)
        # dm_control's physics.step(nstep=200): mj_step2 finishes the step that the
        # reset's forward pass (at qpos0) began, then mj_step, then mj_step1.
        mujoco.mj_step2(m, data)
        mujoco.mj_step(m, data, 199)
        mujoco.mj_step1(m, data)
        data.time = 0

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos[:, 1:], state.qvel], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        return tolerance(state.data("sensordata")[:, self.speed], bounds=(RUN_SPEED, float("inf")),
                         margin=RUN_SPEED, value_at_margin=0, sigmoid="linear")


MIRRORS = [DmcCheetahRun]
