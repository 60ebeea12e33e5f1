"""Mirrors of gymnasium's v5 Ant, Humanoid and HumanoidStandup.

``ant``, ``humanoid`` and ``humanoid-standup`` reproduce Ant-v5, Humanoid-v5
and HumanoidStandup-v5 with gymnasium's default arguments: the same MJCF
(``ant.xml``, ``humanoid.xml``, ``humanoidstandup.xml``, copied verbatim beside
this module; RK4, timestep 0.01 s / 0.003 s), frame skip 5 (control dt = 0.05 s
/ 0.015 s), reset noise, observation, reward and its terms, termination and
TimeLimit 1000, so a return here is a return there. A test steps each mirror
and gymnasium's env from the same states and compares them step by step.

The observations and contact costs read MjData fields as gymnasium does right
after ``do_simulation`` (``mj_step`` frame-skip times, then
``mj_rnePostConstraint``): the task's ``data_fields`` at ``data_stage =
"last_substep"`` (`mjrl.physics_data`). These fields (``cfrc_ext``,
``cinert``, ``cvel``, ``qfrc_actuator``, body positions ``xpos``/``xipos``)
come from the last substep's forward passes, so they describe the state a
substep (with RK4, the last stage of it) before the new ``qpos``, ``qvel``;
the mirror uses them exactly so. After a reset they are those of
``mj_forward`` at the reset state, and ``cfrc_ext`` is 0.

Notation: x_h, x_{h+1} the states before and after control step h, a_h the
action as given (the ctrl costs see it unclipped; MuJoCo clamps the applied
control to the ctrlrange), z = qpos[2] the torso height, F = cfrc_ext
``[nbody, 6]`` (body 0 is the world, always 0), dt the control step.

Ant-v5 (``ant``)::

    v_x     = (xpos_torso,x(x_{h+1}) - xpos_torso,x(x_h)) / dt        torso = body 1
    healthy = all of (qpos, qvel) finite and 0.2 <= z <= 1.0
    reward  = (v_x + 1.0 healthy(x_{h+1})) - (0.5 |a_h|^2 + 5e-4 |clip(F, -1, 1)|^2)
    terminated when not healthy(x_{h+1})
    obs     = (qpos[2:], qvel, clip(F[1:], -1, 1))           13 + 14 + 78 = 105
    reset   qpos0 + U(-0.1, 0.1) per coordinate, 0.1 N(0, 1) per velocity

Humanoid-v5 (``humanoid``), with the mass centre c = sum_b m_b xipos_b / sum_b m_b::

    v_x     = (c_x(x_{h+1}) - c_x(x_h)) / dt
    healthy = 1.0 < z < 2.0
    reward  = (1.25 v_x + 5.0 healthy(x_{h+1}))
              - (0.1 |a_h|^2 + min(5e-7 |F|^2, 10))
    terminated when not healthy(x_{h+1})
    obs     = (qpos[2:], qvel, cinert[1:], cvel[1:], qfrc_actuator[6:], F[1:])
              22 + 23 + 130 + 78 + 17 + 78 = 348
    reset   qpos0 + U(-0.01, 0.01) per coordinate, U(-0.01, 0.01) per velocity

HumanoidStandup-v5 (``humanoid-standup``), the same body lying down::

    reward  = z(x_{h+1}) / timestep - 0.1 |a_h|^2 - min(5e-7 |F|^2, 10) + 1
    never terminates; obs and reset as Humanoid's (348 entries)

Here timestep is MuJoCo's (0.003 s), not the control step, as in gymnasium.
Each reward term gymnasium reports in ``info`` is ``reward_terms``; the cost
is the reward negated, summed in gymnasium's order. The healthy reward is 0 on
the step that terminates, as in v5. Horizon 1000 (reaching it truncates),
discount 0.99; benchmark score = gymnasium's return = -(episode cost).
"""

from __future__ import annotations

import numpy as np

from mjrl.model import body_names, coordinate_names
from mjrl.task import State
from mjrl.tasks.gym_locomotion import GymMirror


class GymBody(GymMirror):
    """Shared parts of the Ant and Humanoid mirrors (gymnasium's defaults).

    Class attributes:
        reset_noise: s, ``reset_noise_scale``.
        normal_qvel_noise: velocities get ``s * N(0, 1)`` instead of ``U(-s, s)``.
    """

    frame_skip = 5
    data_stage = "last_substep"
    reset_noise = 0.01
    normal_qvel_noise = False

    def initial_state(self, rng: np.random.Generator, n: int):
        m, s = self.model, self.reset_noise
        qpos = m.qpos0 + rng.uniform(low=-s, high=s, size=(n, m.nq))
        if self.normal_qvel_noise:
            qvel = np.zeros(m.nv) + s * rng.standard_normal((n, m.nv))
        else:
            qvel = np.zeros(m.nv) + rng.uniform(low=-s, high=s, size=(n, m.nv))
        return qpos, qvel

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        return -self.reward(self.reward_terms(state, action, next_state))


def _flat(a: np.ndarray) -> np.ndarray:
    return a.reshape(a.shape[0], -1)


SPATIAL = (".rx", ".ry", ".rz", ".tx", ".ty", ".tz")  # MuJoCo's (rotation, translation)


def _body_names(model, field: str, parts) -> list[str]:
    """``field[<body>]<part>`` for every body but the world and every part."""
    return [f"{field}[{b}]{p}" for b in body_names(model)[1:] for p in parts]


def _free_body_names(model) -> list[str]:
    """The names of qpos[2:] and qvel, the observation's first entries."""
    qpos, qvel = coordinate_names(model)
    return [f"qpos[{n}]" for n in qpos[2:]] + [f"qvel[{n}]" for n in qvel]


class Ant(GymBody):
    name = "ant"
    xml = "ant.xml"
    benchmark = "gymnasium Ant-v5"
    description = "gymnasium Ant-v5 mirror: a quadruped runs forward (cost = -reward)"
    data_fields = ("xpos", "cfrc_ext")
    forward_weight = 1.0
    ctrl_weight = 0.5
    contact_weight = 5e-4
    healthy_reward = 1.0
    healthy_z = (0.2, 1.0)
    contact_force_range = (-1.0, 1.0)
    reset_noise = 0.1
    normal_qvel_noise = True
    main_body = 1  # the torso

    def contact_forces(self, state: State) -> np.ndarray:
        """cfrc_ext clipped to the contact force range, ``[N, nbody, 6]``."""
        return np.clip(state.data("cfrc_ext"), *self.contact_force_range)

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos[:, 2:], state.qvel,
                               _flat(self.contact_forces(state)[:, 1:])], axis=1)

    def observation_names(self) -> list[str]:
        return _free_body_names(self.model) + _body_names(self.model, "cfrc_ext", SPATIAL)

    def healthy(self, state: State) -> np.ndarray:
        z = state.qpos[:, 2]
        finite = np.isfinite(state.qpos).all(1) & np.isfinite(state.qvel).all(1)
        return finite & (self.healthy_z[0] <= z) & (z <= self.healthy_z[1])

    def terminal(self, state: State) -> np.ndarray:
        return ~self.healthy(state)

    def reward_terms(self, state: State, action: np.ndarray, next_state: State) -> dict:
        """gymnasium's ``info`` reward terms, ``[N]`` each."""
        b = self.main_body
        x_velocity = (next_state.data("xpos")[:, b, 0] - state.data("xpos")[:, b, 0]) / self.dt
        ctrl_cost = self.ctrl_weight * np.sum(np.square(action), axis=1)
        contact_cost = self.contact_weight * np.sum(
            np.square(_flat(self.contact_forces(next_state))), axis=1)
        return {"reward_forward": x_velocity * self.forward_weight,
                "reward_ctrl": -ctrl_cost,
                "reward_contact": -contact_cost,
                "reward_survive": self.healthy(next_state) * self.healthy_reward}

    @staticmethod
    def reward(t: dict) -> np.ndarray:
        """gymnasium's sum: (forward + healthy) - (ctrl + contact)."""
        return (t["reward_forward"] + t["reward_survive"]) \
            - (-t["reward_ctrl"] + -t["reward_contact"])


class HumanoidObservation(GymBody):
    """Humanoid's observation and reset, shared with HumanoidStandup."""

    data_fields = ("xipos", "cinert", "cvel", "qfrc_actuator", "cfrc_ext")
    ctrl_weight = 0.1
    contact_weight = 5e-7
    contact_cost_max = 10.0

    def observe(self, state: State) -> np.ndarray:
        return np.concatenate([state.qpos[:, 2:], state.qvel,
                               _flat(state.data("cinert")[:, 1:]),
                               _flat(state.data("cvel")[:, 1:]),
                               state.data("qfrc_actuator")[:, 6:],
                               _flat(state.data("cfrc_ext")[:, 1:])], axis=1)

    def observation_names(self) -> list[str]:
        m = self.model
        _, qvel = coordinate_names(m)
        return (_free_body_names(m) + _body_names(m, "cinert", [f"[{k}]" for k in range(10)])
                + _body_names(m, "cvel", SPATIAL)
                + [f"qfrc_actuator[{n}]" for n in qvel[6:]]
                + _body_names(m, "cfrc_ext", SPATIAL))

    def contact_cost(self, state: State) -> np.ndarray:
        """min(w |cfrc_ext|^2, max), ``[N]``."""
        square = self.contact_weight * np.sum(np.square(_flat(state.data("cfrc_ext"))), axis=1)
        return np.clip(square, -np.inf, self.contact_cost_max)


class Humanoid(HumanoidObservation):
    name = "humanoid"
    xml = "humanoid.xml"
    benchmark = "gymnasium Humanoid-v5"
    description = "gymnasium Humanoid-v5 mirror: walk forward without falling (cost = -reward)"
    forward_weight = 1.25
    healthy_reward = 5.0
    healthy_z = (1.0, 2.0)

    def __init__(self):
        mass = self.model.body_mass.copy()
        self.mass, self.total_body_mass = mass, mass.sum()

    def mass_center(self, state: State) -> np.ndarray:
        """(x, y) of the mass centre from ``xipos``, ``[N, 2]``."""
        num = np.einsum("b,nbj->nj", self.mass, state.data("xipos"))
        return (num / self.total_body_mass)[:, 0:2]

    def healthy(self, state: State) -> np.ndarray:
        z = state.qpos[:, 2]
        return (self.healthy_z[0] < z) & (z < self.healthy_z[1])

    def terminal(self, state: State) -> np.ndarray:
        return ~self.healthy(state)

    def reward_terms(self, state: State, action: np.ndarray, next_state: State) -> dict:
        """gymnasium's ``info`` reward terms, ``[N]`` each."""
        x_velocity = (self.mass_center(next_state)[:, 0] - self.mass_center(state)[:, 0]) \
            / self.dt
        ctrl_cost = self.ctrl_weight * np.sum(np.square(action), axis=1)
        return {"reward_survive": self.healthy(next_state) * self.healthy_reward,
                "reward_forward": self.forward_weight * x_velocity,
                "reward_ctrl": -ctrl_cost,
                "reward_contact": -self.contact_cost(next_state)}

    @staticmethod
    def reward(t: dict) -> np.ndarray:
        """gymnasium's sum: (forward + healthy) - (ctrl + contact)."""
        return (t["reward_forward"] + t["reward_survive"]) \
            - (-t["reward_ctrl"] + -t["reward_contact"])


class HumanoidStandup(HumanoidObservation):
    name = "humanoid-standup"
    xml = "humanoidstandup.xml"
    benchmark = "gymnasium HumanoidStandup-v5"
    description = "gymnasium HumanoidStandup-v5 mirror: stand up from lying (cost = -reward)"

    def reward_terms(self, state: State, action: np.ndarray, next_state: State) -> dict:
        """gymnasium's ``info`` reward terms, ``[N]`` each."""
        uph_cost = (next_state.qpos[:, 2] - 0) / self.model.opt.timestep
        quad_ctrl_cost = self.ctrl_weight * np.sum(np.square(action), axis=1)
        return {"reward_linup": uph_cost, "reward_quadctrl": -quad_ctrl_cost,
                "reward_impact": -self.contact_cost(next_state)}

    @staticmethod
    def reward(t: dict) -> np.ndarray:
        """gymnasium's sum: uph - ctrl - impact + 1."""
        return t["reward_linup"] - -t["reward_quadctrl"] - -t["reward_impact"] + 1


GYM_BODY_MIRRORS = [Ant, Humanoid, HumanoidStandup]
