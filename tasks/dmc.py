"""Mirrors of two dm_control suite tasks: cartpole swing-up and pendulum swing-up.

The MJCF is dm_control's (``dmc_cartpole.xml``, ``dmc_pendulum.xml``: the
suite's XML with its ``./common`` includes inlined). One control step is one
physics step, as in the suite; the episode is dm_control's time limit, 1000
steps (10 s and 20 s), and never terminates. Rewards are computed with
dm_control's own ``rewards.tolerance`` on the post-step state, from
``cos/sin(qpos)`` (equal to dm_control's ``xmat`` entries to 2e-16).

Cost per step: c = 1 - r, where r in [0, 1] is the dm_control reward:

* cartpole swing-up (x cart position, theta pole angle, 0 = up, u = action)::

    r = (1 + cos theta)/2 * (4 + tol(u, 1, quadratic, 0))/5
        * (1 + tol(theta_dot, 5))/2 * (1 + tol(x, 2))/2

  with ``tol(z, m) = 0.1 ** ((z/m)^2)`` (gaussian, bounds (0, 0)) and
  ``tol(u, 1, quadratic, 0) = max(0, 1 - u^2)``; u is the raw action.

* pendulum swing-up: ``r = 1 if cos theta >= cos 8 deg else 0`` (sparse).

Initial states (dm_control's distributions, drawn from a numpy Generator):
cartpole ``x ~ 0.01 N(0,1)``, ``theta ~ pi + 0.01 N(0,1)``, velocities
``0.01 N(0,1)``; pendulum ``theta ~ U(-pi, pi)``, ``theta_dot = 0``.

Observations, flattened in dm_control's order: cartpole
``(x, cos theta, sin theta, x_dot, theta_dot)`` (position, velocity); pendulum
``(cos theta, sin theta, theta_dot)`` (orientation, velocity).

Benchmark score of an episode = dm_control's return = sum_h (1 - c_h).
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State, Task


class DmcMirror(Task):
    """Common settings of the dm_control mirrors."""

    horizon = 1000
    frame_skip = 1
    discount = 0.99

    def benchmark_score(self, episode_cost: np.ndarray, episode_length: np.ndarray) -> np.ndarray:
        """dm_control's episode return, ``sum_h (1 - c_h) = length - cost``, ``[N]``."""
        return np.asarray(episode_length, dtype=np.float64) - np.asarray(episode_cost)


class DmcCartpoleSwingup(DmcMirror):
    name = "dmc-cartpole-swingup"
    xml = "dmc_cartpole.xml"
    benchmark = "dm_control cartpole-swingup"
    description = "dm_control cartpole swingup mirror (cost = 1 - reward)"

    def initial_state(self, rng: np.random.Generator, n: int):
        qpos = np.stack([0.01 * rng.standard_normal(n),
                         np.pi + 0.01 * rng.standard_normal(n)], axis=1)
        qvel = 0.01 * rng.standard_normal((n, 2))
        return qpos, qvel

    def observe(self, state: State) -> np.ndarray:
        x, theta = state.qpos[:, 0], state.qpos[:, 1]
        return np.stack([x, np.cos(theta), np.sin(theta), state.qvel[:, 0], state.qvel[:, 1]],
                        axis=1)

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        x, theta = next_state.qpos[:, 0], next_state.qpos[:, 1]
        upright = (np.cos(theta) + 1) / 2
        centered = (1 + tolerance(x, margin=2)) / 2
        small_control = (4 + tolerance(action[:, 0], margin=1, value_at_margin=0,
                                       sigmoid="quadratic")) / 5
        small_velocity = (1 + tolerance(next_state.qvel[:, 1], margin=5)) / 2
        return 1.0 - upright * small_control * small_velocity * centered


class DmcPendulumSwingup(DmcMirror):
    name = "dmc-pendulum-swingup"
    xml = "dmc_pendulum.xml"
    benchmark = "dm_control pendulum-swingup"
    description = "dm_control pendulum swingup mirror (cost = 1 - sparse reward)"
    cos_bound = np.cos(np.deg2rad(8))

    def initial_state(self, rng: np.random.Generator, n: int):
        return rng.uniform(-np.pi, np.pi, size=(n, 1)), np.zeros((n, 1))

    def observe(self, state: State) -> np.ndarray:
        theta = state.qpos[:, 0]
        return np.stack([np.cos(theta), np.sin(theta), state.qvel[:, 0]], axis=1)

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        return 1.0 - tolerance(np.cos(next_state.qpos[:, 0]), bounds=(self.cos_bound, 1.0))


DMC_MIRRORS = [DmcCartpoleSwingup, DmcPendulumSwingup]
