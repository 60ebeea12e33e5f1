"""Hover: lift a ball from the floor to 1 m and hold it there.

    c(x, a) = (z - 1)^2 + 0.01 z_dot^2 + 0.001 a^2,   dt = 0.02 s, H = 100
"""

import numpy as np

from mjrl import Task


class Hover(Task):
    name = "hover"
    xml = "hover.xml"  # beside this file
    horizon = 100
    frame_skip = 2
    discount = 0.99
    description = "thrust-driven ball: rise to 1 m and hold"

    def initial_state(self, rng, n):
        z = rng.uniform(0.0, 0.5, size=(n, 1))
        return z, np.zeros((n, 1))

    def observe(self, state):
        return np.concatenate([state.qpos - 1.0, state.qvel], axis=1)

    def cost(self, state, action):
        z, v = state.qpos[:, 0], state.qvel[:, 0]
        return (z - 1.0) ** 2 + 0.01 * v**2 + 1e-3 * np.sum(action**2, axis=1)
