"""Point-mass reach: push a puck on a plane to a random target and stop there.

State x = (p, g, p_dot, g_dot) with puck position p = (x, y), target g; the
target sits on force-free slide joints (``goal_joints``), so g_dot = 0 always.

Cost per control step (dt = 0.02 s, H = 150 steps = 3 s, discount 0.99):

    c(x, a) = 10 ||p - g||^2  +  0.01 ||a||^2

exact at the state (positions are qpos).
Initial state: p, g ~ U([-0.25, 0.25]^2) independently, p_dot ~ N(0, 0.01^2 I).
Observation: (p, p - g, p_dot).
"""

import numpy as np

from mjrl.task import State, Task


class PointMassReach(Task):
    name = "point-mass-reach"
    xml = "pointmass.xml"
    horizon = 150
    frame_skip = 2
    discount = 0.99
    description = "2-D point mass: reach a random target on the plane and stop"
    goal_joints = ("target_x", "target_y")

    def initial_state(self, rng: np.random.Generator, n: int):
        qpos = rng.uniform(-0.25, 0.25, size=(n, 4))
        qvel = np.concatenate([rng.normal(0.0, 0.01, size=(n, 2)), np.zeros((n, 2))], axis=1)
        return qpos, qvel

    def observe(self, state: State) -> np.ndarray:
        p, g = state.qpos[:, :2], state.qpos[:, 2:]
        return np.concatenate([p, p - g, state.qvel[:, :2]], axis=1)

    def observation_names(self) -> list[str]:
        return ["qpos[x]", "qpos[y]", "x - target_x", "y - target_y", "qvel[x]", "qvel[y]"]

    def cost(self, state: State, action: np.ndarray) -> np.ndarray:
        p, g = state.qpos[:, :2], state.qpos[:, 2:]
        return 10.0 * np.sum((p - g) ** 2, axis=1) + 0.01 * np.sum(action**2, axis=1)
