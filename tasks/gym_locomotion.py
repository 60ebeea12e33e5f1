"""Mirrors of gymnasium's v5 MuJoCo locomotion benchmarks.

``half-cheetah``, ``hopper``, ``walker2d`` and ``swimmer`` reproduce
HalfCheetah-v5, Hopper-v5, Walker2d-v5 and Swimmer-v5 with gymnasium's default
arguments: the same MJCF (copied verbatim beside this module, except that
half_cheetah.xml drops ``settotalmass="14"``, deprecated in MuJoCo 4 and
applied after compiling instead: `Task.total_mass`), frame skip,
reset noise, observation, reward and termination, so a return here is a return
there. A test steps each mirror and gymnasium's own env from the same states
and compares observations, costs and terminations.

Cost per control step (dt = frame_skip * timestep), the gymnasium reward negated:

    c(x_h, a_h, x_{h+1}) = -( w_f (q0_{h+1} - q0_h) / dt  +  r_alive * healthy(x_{h+1}) )
                           + w_c |a_h|^2

q0 is the first generalized coordinate (rootx, or slider1 for the swimmer),
``a_h`` the action as given (the ctrl cost sees it unclipped; MuJoCo clamps
the applied control to ctrlrange [-1, 1]). ``r_alive`` is 1 for the hopper and
walker and 0 otherwise. As in v5, the healthy reward is 0 on the step that
terminates, so the terminating transition costs ``-(w_f v_x - w_c |a|^2)``.
Hopper and walker terminate when ``healthy(x)`` is false.

Initial state: ``qpos0 + U(-s, s)`` on every coordinate and ``U(-s, s)`` on
every velocity (HalfCheetah: ``s * N(0, 1)`` on the velocities), with the noise
drawn in gymnasium's order, so ``reset(seed=k)`` of a single episode draws
exactly gymnasium's numbers.

Observation: ``(qpos[k:], qvel)`` with the first k positions dropped (k = 1,
the swimmer k = 2); hopper and walker clip the velocities in the observation
(only there) to [-10, 10].

Horizon 1000 (gymnasium's TimeLimit; reaching it truncates), discount 0.99.
Benchmark score of an episode = gymnasium's return = -(episode cost).
"""

from __future__ import annotations

import numpy as np

from mjrl.model import coordinate_names
from mjrl.task import State, Task


class GymMirror(Task):
    """What every gymnasium mirror shares: TimeLimit 1000, discount 0.99, and the
    benchmark score of an episode, gymnasium's return, = -(episode cost)."""

    horizon = 1000
    discount = 0.99

    def benchmark_return(self, episode_cost: np.ndarray, episode_length: np.ndarray) -> np.ndarray:
        """gymnasium's episode return: the negated episode cost, ``[N]``."""
        return -np.asarray(episode_cost, dtype=np.float64)


class GymLocomotion(GymMirror):
    """Shared machinery of the gymnasium v5 locomotion mirrors.

    Class attributes (gymnasium's constructor defaults):
        forward_weight: w_f, ``forward_reward_weight``.
        ctrl_weight: w_c, ``ctrl_cost_weight``.
        healthy_reward: r_alive, paid on every step whose next state is healthy.
        reset_noise: s, ``reset_noise_scale``.
        normal_qvel_noise: velocities get ``s * N(0, 1)`` instead of ``U(-s, s)``.
        obs_skip: k, leading positions left out of the observation.
        obs_qvel_clip: velocities in the observation are clipped to +-this (None: not).
    """

    forward_weight = 1.0
    ctrl_weight = 0.1
    healthy_reward = 0.0
    reset_noise = 0.1
    normal_qvel_noise = False
    obs_skip = 1
    obs_qvel_clip: float | None = None

    def initial_state(self, rng: np.random.Generator, n: int):
        m, s = self.model, self.reset_noise
        qpos = m.qpos0 + rng.uniform(low=-s, high=s, size=(n, m.nq))
        if self.normal_qvel_noise:
            qvel = np.zeros(m.nv) + s * rng.standard_normal((n, m.nv))
        else:
            qvel = np.zeros(m.nv) + rng.uniform(low=-s, high=s, size=(n, m.nv))
        return qpos, qvel

    def observe(self, state: State) -> np.ndarray:
        qvel = state.qvel
        if self.obs_qvel_clip is not None:
            qvel = np.clip(qvel, -self.obs_qvel_clip, self.obs_qvel_clip)
        return np.concatenate([state.qpos[:, self.obs_skip:], qvel], axis=1)

    def observation_names(self) -> list[str]:
        qpos, qvel = coordinate_names(self.model)
        return [f"qpos[{n}]" for n in qpos[self.obs_skip:]] + [f"qvel[{n}]" for n in qvel]

    def healthy(self, state: State) -> np.ndarray:
        """Which episodes are healthy, ``[N]`` bool (always, unless overridden)."""
        return np.ones(state.n, dtype=bool)

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        x_velocity = (next_state.qpos[:, 0] - state.qpos[:, 0]) / self.dt
        ctrl_cost = self.ctrl_weight * np.sum(np.square(action), axis=1)
        alive = self.healthy_reward * self.healthy(next_state)
        # gymnasium's summation order: (forward + healthy) - ctrl.
        return -((self.forward_weight * x_velocity + alive) - ctrl_cost)


class HalfCheetah(GymLocomotion):
    name = "half-cheetah"
    xml = "half_cheetah.xml"
    frame_skip = 5
    total_mass = 14.0  # gymnasium's XML has settotalmass="14" (deprecated in MuJoCo 4)
    benchmark = "gymnasium HalfCheetah-v5"
    description = "gymnasium HalfCheetah-v5 mirror: run forward (cost = -reward)"
    ctrl_weight = 0.1
    reset_noise = 0.1
    normal_qvel_noise = True


class Hopper(GymLocomotion):
    name = "hopper"
    xml = "hopper.xml"
    frame_skip = 4
    benchmark = "gymnasium Hopper-v5"
    description = "gymnasium Hopper-v5 mirror: hop forward without falling (cost = -reward)"
    ctrl_weight = 1e-3
    healthy_reward = 1.0
    reset_noise = 5e-3
    obs_qvel_clip = 10.0

    def healthy(self, state: State) -> np.ndarray:
        """0.7 < z, |angle| < 0.2 and |s| < 100 for every s in (qpos[2:], qvel), strictly."""
        q = state.qpos
        s = np.concatenate([q[:, 2:], state.qvel], axis=1)
        in_range = ((s > -100.0) & (s < 100.0)).all(axis=1)
        return in_range & (q[:, 1] > 0.7) & (q[:, 2] > -0.2) & (q[:, 2] < 0.2)

    def terminal(self, state: State) -> np.ndarray:
        return ~self.healthy(state)


class Walker2d(GymLocomotion):
    name = "walker2d"
    xml = "walker2d_v5.xml"
    frame_skip = 4
    benchmark = "gymnasium Walker2d-v5"
    description = "gymnasium Walker2d-v5 mirror: walk forward without falling (cost = -reward)"
    ctrl_weight = 1e-3
    healthy_reward = 1.0
    reset_noise = 5e-3
    obs_qvel_clip = 10.0

    def healthy(self, state: State) -> np.ndarray:
        """0.8 < z < 2 and -1 < angle < 1, strictly."""
        z, angle = state.qpos[:, 1], state.qpos[:, 2]
        return (z > 0.8) & (z < 2.0) & (angle > -1.0) & (angle < 1.0)

    def terminal(self, state: State) -> np.ndarray:
        return ~self.healthy(state)


class Swimmer(GymLocomotion):
    name = "swimmer"
    xml = "swimmer.xml"
    frame_skip = 4
    benchmark = "gymnasium Swimmer-v5"
    description = "gymnasium Swimmer-v5 mirror: swim forward in a viscous fluid (cost = -reward)"
    ctrl_weight = 1e-4
    reset_noise = 0.1
    obs_skip = 2


GYM_MIRRORS = [HalfCheetah, Hopper, Walker2d, Swimmer]
