"""Mirrors of gymnasium's v5 InvertedPendulum and InvertedDoublePendulum.

``inverted-pendulum`` and ``inverted-double-pendulum`` reproduce
InvertedPendulum-v5 and InvertedDoublePendulum-v5 with gymnasium's default
arguments: the same MJCF (``inverted_pendulum.xml``,
``inverted_double_pendulum.xml``, copied verbatim beside this module; RK4),
frame skip (2 and 5: control dt = 0.04 s and 0.05 s), reset noise,
observation, reward and its terms, termination and TimeLimit 1000. A test
steps each mirror and gymnasium's env from the same states and compares them.

InvertedPendulum-v5 (``inverted-pendulum``: a cart (slider, qpos[0]) with a
hinged pole, qpos[1] its angle from upright)::

    terminated when (qpos, qvel) is not finite or |qpos[1]| > 0.2   at x_{h+1}
    reward  = 1 if not terminated, else 0
    obs     = (qpos, qvel)                                           4 entries
    reset   qpos0 + U(-0.01, 0.01), U(-0.01, 0.01) per velocity

InvertedDoublePendulum-v5 (``inverted-double-pendulum``: a cart and two poles;
(x_tip, y_tip) the world x and z of the site at the second pole's tip)::

    terminated when y_tip <= 1
    reward  = 10 [not terminated] - (0.01 x_tip^2 + (y_tip - 2)^2)
              - (0.001 qvel[1]^2 + 0.005 qvel[2]^2)
    obs     = (qpos[0], sin qpos[1:], cos qpos[1:], clip(qvel, -10, 10),
               clip(qfrc_constraint[0], -10, 10))                    9 entries
    reset   qpos0 + U(-0.1, 0.1) per coordinate, 0.1 N(0, 1) per velocity

The tip (``site_xpos``) and the cart's constraint force (``qfrc_constraint``,
from the slider's limit) are read as gymnasium reads them after
``do_simulation``: the task's ``data_fields`` at ``data_stage =
"last_substep"`` (`mjrl.physics_data`), from the last substep's forward passes;
the velocities are the new state's. Each reward term gymnasium reports in
``info`` is ``reward_terms``; cost = -reward. Horizon 1000 (reaching it
truncates), discount 0.99; benchmark score = gymnasium's return = -(episode cost).
"""

from __future__ import annotations

import numpy as np

from mjrl.model import coordinate_names
from mjrl.task import State
from mjrl.tasks.gym_locomotion import GymMirror


class InvertedPendulum(GymMirror):
    name = "inverted-pendulum"
    xml = "inverted_pendulum.xml"
    frame_skip = 2
    benchmark = "gymnasium InvertedPendulum-v5"
    description = "gymnasium InvertedPendulum-v5 mirror: balance a pole on a cart"
    reset_noise = 0.01

    def initial_state(self, rng: np.random.Generator, n: int):
        m, s = self.model, self.reset_noise
        qpos = m.qpos0 + rng.uniform(size=(n, m.nq), low=-s, high=s)
        qvel = np.zeros(m.nv) + rng.uniform(size=(n, m.nv), low=-s, high=s)
        return qpos, qvel

    def terminal(self, state: State) -> np.ndarray:
        obs = self.observe(state)
        return ~np.isfinite(obs).all(1) | (np.abs(obs[:, 1]) > 0.2)

    def reward_terms(self, state: State, action: np.ndarray, next_state: State) -> dict:
        """gymnasium's ``info`` reward terms, ``[N]`` each."""
        return {"reward_survive": (~self.terminal(next_state)).astype(np.float64)}

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        return -self.reward_terms(state, action, next_state)["reward_survive"]


class InvertedDoublePendulum(GymMirror):
    name = "inverted-double-pendulum"
    xml = "inverted_double_pendulum.xml"
    frame_skip = 5
    benchmark = "gymnasium InvertedDoublePendulum-v5"
    description = "gymnasium InvertedDoublePendulum-v5 mirror: balance two poles on a cart"
    data_fields = ("site_xpos", "qfrc_constraint")
    data_stage = "last_substep"
    healthy_reward = 10.0
    reset_noise = 0.1

    def initial_state(self, rng: np.random.Generator, n: int):
        m, s = self.model, self.reset_noise
        qpos = m.qpos0 + rng.uniform(low=-s, high=s, size=(n, m.nq))
        qvel = np.zeros(m.nv) + rng.standard_normal((n, m.nv)) * s
        return qpos, qvel

    def observe(self, state: State) -> np.ndarray:
        q = state.qpos
        return np.concatenate([q[:, :1], np.sin(q[:, 1:]), np.cos(q[:, 1:]),
                               np.clip(state.qvel, -10, 10),
                               np.clip(state.data("qfrc_constraint"), -10, 10)[:, :1]], axis=1)

    def observation_names(self) -> list[str]:
        qpos, qvel = coordinate_names(self.model)
        return ([f"qpos[{qpos[0]}]"] + [f"sin qpos[{n}]" for n in qpos[1:]]
                + [f"cos qpos[{n}]" for n in qpos[1:]] + [f"qvel[{n}]" for n in qvel]
                + [f"qfrc_constraint[{qvel[0]}]"])

    def terminal(self, state: State) -> np.ndarray:
        return state.data("site_xpos")[:, 0, 2] <= 1

    def reward_terms(self, state: State, action: np.ndarray, next_state: State) -> dict:
        """gymnasium's ``info`` reward terms, ``[N]`` each."""
        tip = next_state.data("site_xpos")[:, 0]
        x, y = tip[:, 0], tip[:, 2]
        v1, v2 = next_state.qvel[:, 1], next_state.qvel[:, 2]
        dist_penalty = 0.01 * x**2 + (y - 2) ** 2
        vel_penalty = 1e-3 * v1**2 + 5e-3 * v2**2
        alive_bonus = self.healthy_reward * ~(y <= 1)
        return {"reward_survive": alive_bonus, "distance_penalty": -dist_penalty,
                "velocity_penalty": -vel_penalty}

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        t = self.reward_terms(state, action, next_state)
        return -(t["reward_survive"] - -t["distance_penalty"] - -t["velocity_penalty"])


GYM_PENDULUM_MIRRORS = [InvertedPendulum, InvertedDoublePendulum]
