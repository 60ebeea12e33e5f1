"""Cart-pole swing-up and balance: push the cart so the pole gets (or stays) upright.

State x = (x_cart, theta, x_cart_dot, theta_dot); theta = 0 upright. The cart
is pushed with a force of at most 10 N and rides a rail limited to +-2 m.

Cost per control step (dt = 0.02 s, H = 250 steps = 5 s, discount 0.99):

    c(x, a) = (1 - cos theta) / 2  +  0.05 x_cart^2  +  0.001 a^2

which is 1 with the pole hanging down at the centre and 0 upright there.
Initial state: the pole hanging down, theta ~ pi + N(0, 0.1^2),
x_cart ~ N(0, 0.01^2), velocities ~ N(0, 0.01^2).
Observation: (x_cart, cos theta, sin theta, x_cart_dot, theta_dot).

Cart-pole balance (``cartpole-balance``): the same model, cost, dt, horizon and
observation, started near upright: theta ~ N(0, 0.1^2), x_cart ~ U(-0.5, 0.5),
velocities ~ N(0, 0.01^2). Both costs are exact at the state (from qpos).
"""

import numpy as np

from mjrl.task import State, Task


class CartpoleSwingup(Task):
    name = "cartpole-swingup"
    xml = "cartpole.xml"
    horizon = 250
    frame_skip = 2
    discount = 0.99
    description = "cart-pole: swing the pole up from hanging down and balance it"

    def initial_state(self, rng: np.random.Generator, n: int):
        qpos = np.stack([rng.normal(0.0, 0.01, n), np.pi + rng.normal(0.0, 0.1, n)], axis=1)
        qvel = rng.normal(0.0, 0.01, size=(n, 2))
        return qpos, qvel

    def observe(self, state: State) -> np.ndarray:
        x, theta = state.qpos[:, 0], state.qpos[:, 1]
        return np.stack(
            [x, np.cos(theta), np.sin(theta), state.qvel[:, 0], state.qvel[:, 1]], axis=1
        )

    def observation_names(self) -> list[str]:
        return ["qpos[slider]", "cos qpos[hinge]", "sin qpos[hinge]", "qvel[slider]",
                "qvel[hinge]"]

    def cost(self, state: State, action: np.ndarray) -> np.ndarray:
        x, theta = state.qpos[:, 0], state.qpos[:, 1]
        return 0.5 * (1.0 - np.cos(theta)) + 0.05 * x**2 + 1e-3 * np.sum(action**2, axis=1)


class CartpoleBalance(CartpoleSwingup):
    name = "cartpole-balance"
    description = "cart-pole: keep the pole upright from a near-upright start, cart centred"

    def initial_state(self, rng: np.random.Generator, n: int):
        qpos = np.stack([rng.uniform(-0.5, 0.5, n), rng.normal(0.0, 0.1, n)], axis=1)
        qvel = rng.normal(0.0, 0.01, size=(n, 2))
        return qpos, qvel
