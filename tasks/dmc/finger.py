"""dm_control finger: spin, turn_easy, turn_hard.

A two-joint finger (proximal, distal; both actuated) and a free-spinning
body on a hinge. Every observation is dm_control's sensor readings: joint angles
and velocities, the framepos of the spinner's tip, the target and the hinge
(at the new state), and the two fingertip touch sensors (as dm_control leaves
them: from the last physics substep's forward pass). With
``tip = tip_xz - hinge_xz`` and ``target = target_xz - hinge_xz``:

* spin: ``r = 1 if hinge_velocity <= -15 else 0``;
* turn (easy: target radius 0.07, hard: 0.03):
  ``dist = |target - tip| - radius``, ``r = 1 if dist <= 0 else 0``.

Observation: position ``(proximal, distal, tip)``, velocity ``(proximal, distal,
hinge velocities)``, touch ``log1p(touchtop, touchbottom)``; turn adds
``target`` and ``dist`` (9 / 12 numbers).
Initial state: turn draws the target angle ``a ~ U(-pi, pi)``, the target at
``hinge + 0.13 (sin a, cos a)`` (in x, z; the goal joints); then, as for spin,
dm_control's rejection sampling of collision-free joint angles (proximal and
distal ~ U(range), hinge ~ U(-pi, pi), at most 1000 attempts), at rest.
spin sets the hinge damping to 0.03 and hides the target (as dm_control does).
Control step 0.02 s (2 physics steps), 1000 steps.
"""

from __future__ import annotations

import numpy as np

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror

SPIN_VELOCITY = 15.0
SUITE_TARGET_XZ = (0.0, 0.4)  # the target site's position in the suite's finger.xml


class DmcFinger(DmcMirror):
    domain = "finger"
    observation_keys = (("position", 4), ("velocity", 3), ("touch", 2))
    xml = "finger.xml"
    frame_skip = 2
    goal_joints = ("target_x", "target_z")
    data_fields = ("sensordata",)

    def __init__(self):
        m = self.model
        self.goal = self.goal_qpos_index()
        self.joint_angles = self.sensor_index("proximal", "distal")
        self.velocities = self.sensor_index("proximal_velocity", "distal_velocity",
                                            "hinge_velocity")
        self.hinge_velocity = self.sensor_index("hinge_velocity")[0]
        xz = [0, 2]
        self.tip, self.target, self.spinner = (self.sensor_index(s)[xz]
                                               for s in ("tip", "target", "spinner"))
        self.touch = self.sensor_index("touchtop", "touchbottom")
        self.target_radius = float(m.site_size[self.site("target"), 0])

    def initialize_episode(self, data, random):
        self.randomize_joints_collision_free(data, random)

    def randomize_joints_collision_free(self, data, random):
        self.collision_free(data, lambda d: self.randomize_joints(d, random), max_attempts=1000)

    def position(self, state: State, sensors: np.ndarray) -> np.ndarray:
        return np.concatenate([sensors[:, self.joint_angles],
                               sensors[:, self.tip] - sensors[:, self.spinner]], axis=1)

    def observe(self, state: State) -> np.ndarray:
        sensors = state.data("sensordata")
        return np.concatenate([self.position(state, sensors), sensors[:, self.velocities],
                               np.log1p(state.sensordata[:, self.touch])], axis=1)


class DmcFingerSpin(DmcFinger):
    task_name = "spin"
    description = "dm_control finger spin mirror (cost = 1 - sparse reward)"

    def __init__(self):
        super().__init__()
        m = self.model
        m.site_rgba[self.site("target"), 3] = 0
        m.site_rgba[self.site("tip"), 3] = 0
        m.dof_damping[self.qvel_index("hinge")] = .03

    def initialize_episode(self, data, random):
        data.qpos[self.goal] = SUITE_TARGET_XZ  # where dm_control leaves the hidden target
        self.randomize_joints_collision_free(data, random)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        velocity = state.data("sensordata")[:, self.hinge_velocity]
        return (velocity <= -SPIN_VELOCITY).astype(np.float64)


class DmcFingerTurn(DmcFinger):
    observation_keys = (("position", 4), ("velocity", 3), ("touch", 2), ("target_position", 2),
                        ("dist_to_target", 0))
    target_size = 0.07

    def __init__(self):
        super().__init__()
        self.model.site_size[self.site("target"), 0] = self.target_size
        self.target_radius = self.target_size

    def initialize_episode(self, data, random):
        m = self.model
        target_angle = random.uniform(-np.pi, np.pi)
        hinge_x, hinge_z = data.xanchor[self.joint("hinge")][[0, 2]]
        radius = m.geom_size[self.geom("cap1")].sum()
        data.qpos[self.goal] = (hinge_x + radius * np.sin(target_angle),
                                hinge_z + radius * np.cos(target_angle))
        self.randomize_joints_collision_free(data, random)

    def target_and_distance(self, sensors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tip = sensors[:, self.tip] - sensors[:, self.spinner]
        target = sensors[:, self.target] - sensors[:, self.spinner]
        return target, np.linalg.norm(target - tip, axis=1) - self.target_radius

    def observe(self, state: State) -> np.ndarray:
        target, distance = self.target_and_distance(state.data("sensordata"))
        return np.concatenate([super().observe(state), target, distance[:, None]], axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        _, distance = self.target_and_distance(state.data("sensordata"))
        return (distance <= 0).astype(np.float64)


class DmcFingerTurnEasy(DmcFingerTurn):
    task_name = "turn_easy"
    target_size = 0.07
    description = "dm_control finger turn_easy mirror (cost = 1 - sparse reward)"


class DmcFingerTurnHard(DmcFingerTurn):
    task_name = "turn_hard"
    target_size = 0.03
    description = "dm_control finger turn_hard mirror (cost = 1 - sparse reward)"


MIRRORS = [DmcFingerSpin, DmcFingerTurnEasy, DmcFingerTurnHard]
