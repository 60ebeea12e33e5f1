"""dm_control fish: upright and swim.

A fish on a free joint in a fluid (density 5000, no gravity) with seven fin and
tail hinges driven by five position servos. With ``up`` = the torso ``xmat`` zz
(the cosine between the torso's z axis and the world's) and, for swim,
``mouth_to_target`` = (target - mouth) in the mouth geom's frame, the reward
after the step is::

    upright:  r = tol(up, bounds=(1, 1), margin=1)                       (gaussian)
    swim:     r = (7 tol(|mouth_to_target|, bounds=(0, R), margin=2 R) + (up + 1)/2) / 8

with R = 0.045, the mouth's and the target's radii. Observation: the seven joint
angles, ``up``, (swim: ``mouth_to_target``), qvel (21 / 24 numbers), poses at the
new state. Initial state: the root orientation ``randn(4)`` normalized, each joint
~ U(-0.2, 0.2), at rest at the suite's position; swim draws the target
``(U(-0.4, 0.4), U(-0.4, 0.4), U(0.1, 0.3))`` into the goal joints (upright
hides it where the suite has it). Control step 0.04 s (10 physics steps), 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror

JOINTS = ("tail1", "tail_twist", "tail2", "finright_roll", "finright_pitch", "finleft_roll",
          "finleft_pitch")
SUITE_TARGET = (0.0, 0.4, 0.1)  # the target geom's position in the suite's fish.xml


class DmcFish(DmcMirror):
    domain = "fish"
    observation_keys = (("joint_angles", 7), ("upright", 0), ("velocity", 13))
    xml = "fish.xml"
    frame_skip = 10
    goal_joints = ("target_x", "target_y", "target_z")
    data_fields = ("xmat", "geom_xpos", "geom_xmat")

    def __init__(self):
        m = self.model
        self.goal = self.goal_qpos_index()
        self.joints = self.qpos_index(*JOINTS)
        self.root_quat = self.qpos_index("root")[0] + np.arange(3, 7)
        self.torso, self.mouth, self.target = self.body("torso"), self.geom("mouth"), \
            self.geom("target")
        self.radii = float(m.geom_size[[self.mouth, self.target], 0].sum())

    def draw_pose(self, data, random):
        quat = random.randn(4)
        data.qpos[self.root_quat] = quat / np.linalg.norm(quat)
        for j in self.joints:
            data.qpos[j] = random.uniform(-.2, .2)

    def upright(self, state: State) -> np.ndarray:
        return state.data("xmat")[:, self.torso, 8]

    def mouth_to_target(self, state: State) -> np.ndarray:
        xpos = state.data("geom_xpos")
        mouth_frame = state.data("geom_xmat")[:, self.mouth].reshape(-1, 3, 3)
        return np.matmul((xpos[:, self.target] - xpos[:, self.mouth])[:, None, :],
                         mouth_frame)[:, 0]

    def velocity(self, state: State) -> np.ndarray:
        return state.qvel[:, :self.suite_nv]


class DmcFishUpright(DmcFish):
    task_name = "upright"
    description = "dm_control fish upright mirror (cost = 1 - reward)"

    def __init__(self):
        super().__init__()
        self.model.geom_rgba[self.target, 3] = 0  # dm_control hides the target

    def initialize_episode(self, data, random):
        self.draw_pose(data, random)
        data.qpos[self.goal] = SUITE_TARGET

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos[:, self.joints], self.upright(state)[:, None],
                               self.velocity(state)], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        return tolerance(self.upright(state), bounds=(1, 1), margin=1)


class DmcFishSwim(DmcFish):
    task_name = "swim"
    observation_keys = (("joint_angles", 7), ("upright", 0), ("target", 3), ("velocity", 13))
    description = "dm_control fish swim mirror (cost = 1 - reward)"

    def initialize_episode(self, data, random):
        self.draw_pose(data, random)
        x = random.uniform(-.4, .4)
        y = random.uniform(-.4, .4)
        z = random.uniform(.1, .3)
        data.qpos[self.goal] = x, y, z

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos[:, self.joints], self.upright(state)[:, None],
                               self.mouth_to_target(state), self.velocity(state)], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        in_target = tolerance(np.linalg.norm(self.mouth_to_target(state), axis=1),
                              bounds=(0, self.radii), margin=2 * self.radii)
        is_upright = 0.5 * (self.upright(state) + 1)
        return (7 * in_target + is_upright) / 8


MIRRORS = [DmcFishUpright, DmcFishSwim]
