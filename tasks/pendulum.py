"""Pendulum swing-up: a torque-limited pendulum must swing up and balance.

State x = (theta, theta_dot), theta = 0 hanging down, theta = pi upright.
The motor torque is limited to 2 N m, less than the 4.9 N m gravity torque of
the horizontal pole, so the policy has to pump energy.

Cost per control step (dt = 0.02 s, H = 250 steps = 5 s, discount 0.99):

    c(x, a) = (1 + cos theta) / 2  +  0.001 a^2

which is 1 hanging down, 0 upright, and smooth everywhere.
Initial state: theta ~ U(-pi, pi), theta_dot ~ N(0, 0.1^2).
Observation: (cos theta, sin theta, theta_dot).
"""

import numpy as np

from mjrl.task import State, Task


class PendulumSwingup(Task):
    name = "pendulum-swingup"
    xml = "pendulum.xml"
    horizon = 250
    frame_skip = 2
    discount = 0.99
    description = "torque-limited pendulum: swing up from a random angle and balance"

    def initial_state(self, rng: np.random.Generator, n: int):
        qpos = rng.uniform(-np.pi, np.pi, size=(n, 1))
        qvel = rng.normal(0.0, 0.1, size=(n, 1))
        return qpos, qvel

    def observe(self, state: State) -> np.ndarray:
        theta = state.qpos[:, 0]
        return np.stack([np.cos(theta), np.sin(theta), state.qvel[:, 0]], axis=1)

    def observation_names(self) -> list[str]:
        return ["cos qpos[hinge]", "sin qpos[hinge]", "qvel[hinge]"]

    def cost(self, state: State, action: np.ndarray) -> np.ndarray:
        theta = state.qpos[:, 0]
        return 0.5 * (1.0 + np.cos(theta)) + 1e-3 * np.sum(action**2, axis=1)
