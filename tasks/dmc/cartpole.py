"""dm_control cartpole: balance, balance_sparse, swingup, swingup_sparse.

x is the cart position, theta the pole angle (0 = up), u the raw action;
``tol`` is dm_control's ``rewards.tolerance`` (default sigmoid gaussian,
``tol(z, margin=m) = 0.1 ** ((z/m)^2)``, 1 inside the bounds). Reward after the step:

* smooth (balance, swingup)::

    r = (1 + cos theta)/2 * (4 + tol(u, margin=1, quadratic, value_at_margin=0))/5
        * (1 + tol(theta_dot, margin=5))/2 * (1 + tol(x, margin=2))/2

  where ``tol(u, 1, quadratic, 0) = max(0, 1 - u^2)``;
* sparse: ``r = tol(x, bounds=(-0.25, 0.25)) * tol(cos theta, bounds=(0.995, 1))``
  (1 inside both, else 0).

``cos theta`` is the pole's ``xmat`` zz, computed as ``cos(qpos)`` (equal to 2e-16).
Initial state (dm_control's draws): swingup ``x ~ 0.01 N(0,1)``,
``theta ~ pi + 0.01 N(0,1)``; balance ``x ~ U(-0.1, 0.1)``, ``theta ~ U(-0.034, 0.034)``;
both ``(x_dot, theta_dot) ~ 0.01 N(0, I)``. Observation ``(x, cos theta,
sin theta, x_dot, theta_dot)`` (position, velocity). Control step 0.01 s (one
RK4 step), 1000 steps.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils.rewards import tolerance

from mjrl.task import State
from mjrl.tasks.dmc.base import DmcMirror


class DmcCartpole(DmcMirror):
    domain = "cartpole"
    observation_keys = (("position", 3), ("velocity", 2))
    xml = "cartpole.xml"
    swing_up = True
    sparse = False

    def initialize_episode(self, data, random):
        nv = self.model.nv
        if self.swing_up:
            data.qpos[0] = .01 * random.randn()
            data.qpos[1] = np.pi + .01 * random.randn()
            data.qpos[2:] = .1 * random.randn(nv - 2)
        else:
            data.qpos[0] = random.uniform(-.1, .1)
            data.qpos[1:] = random.uniform(-.034, .034, nv - 1)
        data.qvel[:] = 0.01 * random.randn(nv)

    def observe(self, state: State) -> np.ndarray:
        x, theta = state.qpos[:, 0], state.qpos[:, 1]
        return np.stack([x, np.cos(theta), np.sin(theta), state.qvel[:, 0], state.qvel[:, 1]],
                        axis=1)

    def reward(self, state: State, action: np.ndarray) -> np.ndarray:
        x, cos_theta = state.qpos[:, 0], np.cos(state.qpos[:, 1])
        if self.sparse:
            return tolerance(x, bounds=(-.25, .25)) * tolerance(cos_theta, bounds=(.995, 1))
        upright = (cos_theta + 1) / 2
        centered = (1 + tolerance(x, margin=2)) / 2
        small_control = (4 + tolerance(action[:, 0], margin=1, value_at_margin=0,
                                       sigmoid="quadratic")) / 5
        small_velocity = (1 + tolerance(state.qvel[:, 1], margin=5)) / 2
        return upright * small_control * small_velocity * centered


class DmcCartpoleBalance(DmcCartpole):
    task_name = "balance"
    swing_up = False
    description = "dm_control cartpole balance mirror (cost = 1 - reward)"


class DmcCartpoleBalanceSparse(DmcCartpole):
    task_name = "balance_sparse"
    swing_up, sparse = False, True
    description = "dm_control cartpole balance_sparse mirror (cost = 1 - sparse reward)"


class DmcCartpoleSwingup(DmcCartpole):
    task_name = "swingup"
    description = "dm_control cartpole swingup mirror (cost = 1 - reward)"


class DmcCartpoleSwingupSparse(DmcCartpole):
    task_name = "swingup_sparse"
    sparse = True
    description = "dm_control cartpole swingup_sparse mirror (cost = 1 - sparse reward)"


MIRRORS = [DmcCartpoleBalance, DmcCartpoleBalanceSparse, DmcCartpoleSwingup,
           DmcCartpoleSwingupSparse]
