"""Acrobot swing-up: drive only the elbow to swing both links up and balance.

State x = (theta1, theta2, theta1_dot, theta2_dot); theta1 = 0 points the
upper arm straight up, theta2 is the elbow angle. Links are 1 m, so the tip's
height above the shoulder is z = cos theta1 + cos(theta1 + theta2).

Cost per control step (dt = 0.02 s, H = 500 steps = 10 s, discount 0.99):

    c(x, a) = (2 - cos theta1 - cos(theta1 + theta2)) / 4  +  0.001 a^2

that is (2 - z) / 4: 1 hanging straight down, 0 upright, exact at the state
(computed from qpos; the ``tip_pos`` sensor is only for viewing).
Initial state: hanging down, theta1 ~ pi + N(0, 0.1^2), theta2 ~ N(0, 0.1^2),
velocities ~ N(0, 0.1^2).
Observation: (cos theta1, sin theta1, cos theta2, sin theta2, theta1_dot, theta2_dot).
"""

import numpy as np

from mjrl.task import State, Task


class AcrobotSwingup(Task):
    name = "acrobot-swingup"
    xml = "acrobot.xml"
    horizon = 500
    frame_skip = 2
    discount = 0.99
    description = "acrobot: swing two links up from hanging down with the elbow motor only"

    def initial_state(self, rng: np.random.Generator, n: int):
        qpos = np.stack([np.pi + rng.normal(0.0, 0.1, n), rng.normal(0.0, 0.1, n)], axis=1)
        qvel = rng.normal(0.0, 0.1, size=(n, 2))
        return qpos, qvel

    def observe(self, state: State) -> np.ndarray:
        q = state.qpos
        return np.concatenate([np.cos(q[:, :1]), np.sin(q[:, :1]), np.cos(q[:, 1:]),
                               np.sin(q[:, 1:]), state.qvel], axis=1)

    def observation_names(self) -> list[str]:
        return ["cos qpos[shoulder]", "sin qpos[shoulder]", "cos qpos[elbow]",
                "sin qpos[elbow]", "qvel[shoulder]", "qvel[elbow]"]

    def cost(self, state: State, action: np.ndarray) -> np.ndarray:
        t1, t2 = state.qpos[:, 0], state.qpos[:, 1]
        z = np.cos(t1) + np.cos(t1 + t2)
        return (2.0 - z) / 4.0 + 1e-3 * np.sum(action**2, axis=1)
