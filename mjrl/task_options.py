"""Task options: observation models, noise and model error, usable on any task.

``with_options(task, ...)`` wraps a `Task` in an `OptionsTask` that changes
what the policy sees and how the plant behaves, without touching the task's
cost (which always sees the true state and the policy's action):

=====================  ====================================================
option                 effect
=====================  ====================================================
``obs="task"``         the task's own observation (default)
``obs="full"``         the full simulator state x = (qpos, qvel, act)
``obs="positions"``    the task's observation without the entries that
                       depend on velocities (found by probing ``observe``
                       with perturbed qvel), so the policy must infer them
``obs_noise=s``        o_h + s * xi_h, xi_h ~ N(0, I): Gaussian sensor noise
``actuator_failure=p`` with probability p, per episode and control step, the
                       whole action fails and the actuators get 0 ("each
                       action has a p chance of failing (doing nothing)")
``process_noise=s``    white generalized-force noise of intensity s: the
                       SDE  M(q) dv = f(q, v, a) dt + s dW  on every degree of
                       freedom except the task's ``goal_joints``; per physics
                       substep of length dt_sim the applied force is
                       s * xi / sqrt(dt_sim), xi ~ N(0, I) (Euler-Maruyama)
``randomize={k: r}``   per-episode model error: each episode gets its own
                       model whose parameters are scaled by factors drawn
                       from U(1 - r, 1 + r), independently per body / dof:
                       ``mass`` (body mass and inertia), ``damping`` (joint
                       damping), ``length`` (a body's geometry: child-body,
                       geom, site and centre-of-mass offsets, geom sizes;
                       inertia scaled by the length factor squared)
=====================  ====================================================

All randomness comes from a generator derived from the reset generator in
`initial_batch`, so one seed determines the noise, failures and models. The
options also parse from ``key=value`` strings (the ``task_options`` config
field and ``--task-option`` flag): ``obs=positions``, ``obs_noise=0.05``,
``actuator_failure=0.5``, ``process_noise=0.1``, ``randomize.mass=0.2``.

Length randomization changes the physics; a task whose cost uses analytic
kinematics with its nominal lengths (the reacher's fingertip) keeps scoring
the nominal geometry.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields
from functools import cached_property

import mujoco
import numpy as np

from mjrl.errors import ConfigError, PluginError
from mjrl.model import State, actuator_names, coordinate_names, forward_states
from mjrl.task import Task

OBS_MODELS = ("task", "full", "positions")
RANDOMIZABLE = ("mass", "damping", "length")
# The largest noise an option takes. A noise this large already swamps any
# observation or blows up the physics at once; beyond it, the arithmetic itself
# overflows (inf), which would look like a task's fault or an empty batch.
MAX_NOISE = 1e6


@dataclass(frozen=True)
class TaskOptions:
    """Observation model, noise and per-episode randomization for a task."""

    obs: str = "task"
    obs_noise: float = 0.0
    actuator_failure: float = 0.0
    process_noise: float = 0.0
    randomize: dict = field(default_factory=dict)

    def validate(self) -> TaskOptions:
        def bad(key, what):
            raise ConfigError(f"task option {key} = {getattr(self, key)!r} is invalid: {what}")

        if self.obs not in OBS_MODELS:
            bad("obs", "choose one of " + ", ".join(OBS_MODELS))
        if not 0 <= self.obs_noise <= MAX_NOISE:
            bad("obs_noise", f"it must lie in [0, {MAX_NOISE:g}] (a standard deviation)")
        if not 0 <= self.actuator_failure <= 1:
            bad("actuator_failure", "it must be a probability in [0, 1]")
        if not 0 <= self.process_noise <= MAX_NOISE:
            bad("process_noise", f"it must lie in [0, {MAX_NOISE:g}] (a noise intensity)")
        for key, r in self.randomize.items():
            if key not in RANDOMIZABLE:
                raise ConfigError(f"task option randomize.{key} is unknown: choose one of "
                                  + ", ".join(f"randomize.{k}" for k in RANDOMIZABLE))
            if not 0 <= r < 1:
                raise ConfigError(f"task option randomize.{key} = {r!r} is invalid: "
                                  "the relative range must lie in [0, 1)")
        return self

    @property
    def active(self) -> bool:
        return bool(self.obs != "task" or self.obs_noise or self.actuator_failure
                    or self.process_noise or any(self.randomize.values()))

    def to_strings(self) -> list[str]:
        """The non-default options as ``key=value`` strings (config form)."""
        out = []
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "randomize":
                out += [f"randomize.{k}={v!r}" for k, v in sorted(value.items()) if v]
            elif value != f.default:
                out.append(f"{f.name}={value}")
        return out

    @classmethod
    def parse(cls, items: list[str] | dict | TaskOptions | None) -> TaskOptions:
        """From ``["obs=positions", "randomize.mass=0.2", ...]`` or a dict of keywords."""
        if items is None:
            return cls()
        if isinstance(items, TaskOptions):
            return items.validate()
        if isinstance(items, dict):
            return cls(**_keywords(items)).validate()
        kwargs: dict = {}
        for item in items:
            key, sep, value = str(item).partition("=")
            key, value = key.strip(), value.strip()
            if not sep or not key or not value:
                raise ConfigError(f"task option {item!r} is not of the form key=value "
                                  "(e.g. obs=positions, obs_noise=0.05)")
            if key.startswith("randomize.") or key.startswith("randomize_"):
                kwargs.setdefault("randomize", {})[key[len("randomize."):]] = _number(key, value)
            elif key == "obs":
                kwargs["obs"] = value
            elif key in ("obs_noise", "actuator_failure", "process_noise"):
                kwargs[key] = _number(key, value)
            else:
                raise ConfigError(_unknown(key))
        return cls(**kwargs).validate()


def _keywords(kwargs: dict) -> dict:
    known = {f.name for f in fields(TaskOptions)}
    for key in kwargs:
        if key not in known:
            raise ConfigError(_unknown(key))
    out = dict(kwargs)
    if "randomize" in out:
        out["randomize"] = {k: float(v) for k, v in dict(out["randomize"]).items()}
    for key in ("obs_noise", "actuator_failure", "process_noise"):
        if key in out:
            out[key] = float(out[key])
    return out


def _unknown(key: str) -> str:
    return (f"unknown task option {key!r}; known options: obs, obs_noise, actuator_failure, "
            "process_noise, randomize.mass, randomize.damping, randomize.length")


def _number(key: str, value: str) -> float:
    try:
        return float(value)
    except ValueError:
        raise ConfigError(f"task option {key} = {value!r} is not a number") from None


def with_options(task: Task, options: TaskOptions | list[str] | dict | None = None,
                 **kwargs) -> Task:
    """``task`` under the given options; the task itself if none is active.

    Example: ``with_options(task, obs="positions", obs_noise=0.05,
    actuator_failure=0.5, process_noise=0.1, randomize={"mass": 0.2})``.
    """
    if kwargs:
        if options is not None:
            raise ConfigError("give task options either as an object or as keywords, not both")
        options = kwargs
    opts = TaskOptions.parse(options)
    if not opts.active:
        return task
    if hasattr(task, "make_sim"):
        raise ConfigError(f"task options need a task simulated by mjrl's BatchSim; "
                          f"{task.name!r} brings its own simulator, so drop the task options")
    return OptionsTask(task, opts)


class OptionsTask(Task):
    """A task seen through `TaskOptions`. Cost, termination, horizon and model
    are the wrapped task's; observation, control and per-episode physics change.

    Attributes:
        base: the wrapped task.
        options: the `TaskOptions`.
    """

    def __init__(self, base: Task, options: TaskOptions):
        self.base = base
        self.options = options.validate()
        for attr in ("name", "xml", "horizon", "frame_skip", "discount", "benchmark",
                     "description", "goal_joints", "data_fields", "data_stage"):
            setattr(self, attr, getattr(base, attr))
        self.rng = np.random.default_rng(0)
        # observe/applied_control/applied_force draw from self.rng when noisy
        noisy = self.options.obs_noise or self.options.actuator_failure \
            or self.options.process_noise
        self.thread_safe = bool(getattr(base, "thread_safe", True)) and not noisy

    @cached_property
    def model(self) -> mujoco.MjModel:
        return self.base.model

    @property
    def act_dim(self) -> int:
        return self.base.act_dim

    @property
    def action_bounds(self):
        return self.base.action_bounds

    # --- resets: derive the option generator, sample per-episode models ------------
    def initial_state(self, rng, n):
        return self.base.initial_state(rng, n)

    def initial_batch(self, rng: np.random.Generator, n: int) -> State:
        """Base initial states; then a fresh option generator (drawn from ``rng``)
        and, with ``randomize``, one model per episode."""
        qpos, qvel = self.base.checked_initial_state(rng, n)
        self.rng = np.random.default_rng(int(rng.integers(2**63)))
        models = self.episode_models(n) if any(self.options.randomize.values()) else None
        return forward_states(self.model, qpos, qvel, step=0, models=models,
                              data_fields=self.data_fields)

    def episode_models(self, n: int) -> list[mujoco.MjModel]:
        """n copies of the model with randomized parameters (see module docstring)."""
        return [randomized_model(self.model, self.options.randomize, self.rng)
                for _ in range(n)]

    # --- what the policy sees ---------------------------------------------------------
    @cached_property
    def position_columns(self) -> np.ndarray:
        """Columns of the task's observation that do not depend on qvel."""
        rng = np.random.default_rng(12345)
        qpos, qvel = self.base.initial_state(rng, 4)
        qvel = np.asarray(qvel, dtype=np.float64)
        fields = self.data_fields
        a = self.base.observe(forward_states(self.model, qpos, qvel, 0, data_fields=fields))
        b = self.base.observe(forward_states(self.model, qpos, qvel + rng.normal(size=qvel.shape)
                                             + 0.5, 0, data_fields=fields))
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        same = np.all(np.abs(a - b) <= 1e-9 * (1.0 + np.abs(a)), axis=0)
        if not same.any():
            raise PluginError(f"task {self.name!r}: every observation entry depends on the "
                              "velocities, so obs=positions would observe nothing")
        return np.flatnonzero(same)

    def observe(self, state: State) -> np.ndarray:
        if self.options.obs == "full":
            o = np.concatenate([state.qpos, state.qvel, state.act], axis=1)
        else:
            o = np.asarray(self.base.observe(state), dtype=np.float64)
            if self.options.obs == "positions":
                o = o[:, self.position_columns]
        if self.options.obs_noise:
            o = o + self.options.obs_noise * self.rng.standard_normal(o.shape)
        return o

    def observation_names(self) -> list[str] | None:
        """The wrapped task's names (of the kept columns with ``obs=positions``); with
        ``obs=full`` qpos, qvel and act by the model's joints and actuators."""
        if self.options.obs == "full":
            m = self.model
            qpos, qvel = coordinate_names(m)
            act = [""] * m.na
            for j, name in enumerate(actuator_names(m)):
                for k in range(int(m.actuator_actnum[j])):
                    act[int(m.actuator_actadr[j]) + k] = f"act[{name}]" + (f"[{k}]" if k else "")
            return [f"qpos[{n}]" for n in qpos] + [f"qvel[{n}]" for n in qvel] + act
        names = self.base.observation_names()
        if names is None or self.options.obs != "positions":
            return names
        return [names[j] for j in self.position_columns]

    def action_names(self) -> list[str]:
        return self.base.action_names()

    # --- the plant --------------------------------------------------------------------
    def cost(self, state, action):
        return self.base.cost(state, action)

    def transition_cost(self, state, action, next_state):
        return self.base.transition_cost(state, action, next_state)

    def terminal(self, state):
        return self.base.terminal(state)

    @property
    def terminates(self) -> bool:
        return self.base.terminates

    def applied_control(self, action: np.ndarray) -> np.ndarray:
        u = np.asarray(self.base.applied_control(action), dtype=np.float64)
        p = self.options.actuator_failure
        if p:
            failed = self.rng.random(u.shape[0]) < p
            u = np.where(failed[:, None], 0.0, u)
        return u

    @cached_property
    def noisy_dofs(self) -> np.ndarray:
        keep = np.ones(self.model.nv, dtype=bool)
        keep[self.base.goal_dofs()] = False
        return keep

    def applied_force(self, n: int, substeps: int) -> np.ndarray | None:
        base = self.base.applied_force(n, substeps)
        s = self.options.process_noise
        if not s:
            return base
        xi = self.rng.standard_normal((n, substeps, self.model.nv)) * self.noisy_dofs
        force = s / np.sqrt(self.model.opt.timestep) * xi
        return force if base is None else base + force

    def benchmark_return(self, episode_cost, episode_length):
        return self.base.benchmark_return(episode_cost, episode_length)

    def info(self) -> dict:
        return {**self.base.info(), "obs_dim": self.obs_dim,
                "options": self.options.to_strings()}


def randomized_model(model: mujoco.MjModel, ranges: dict, rng: np.random.Generator
                     ) -> mujoco.MjModel:
    """A copy of ``model`` with parameters scaled by factors ~ U(1 - r, 1 + r).

    ``ranges`` maps ``mass``, ``damping``, ``length`` to r. Factors are drawn
    per body (mass, length) or per dof (damping), in that order.
    """
    m = copy.copy(model)
    nb = m.nbody

    def factors(r: float, size: int) -> np.ndarray:
        return rng.uniform(1.0 - r, 1.0 + r, size)

    if ranges.get("mass"):
        s = factors(ranges["mass"], nb)
        s[0] = 1.0  # the world body
        m.body_mass[:] = m.body_mass * s
        m.body_inertia[:] = m.body_inertia * s[:, None]
    if ranges.get("damping"):
        m.dof_damping[:] = m.dof_damping * factors(ranges["damping"], m.nv)
    if ranges.get("length"):
        s = factors(ranges["length"], nb)
        s[0] = 1.0
        children = np.arange(nb)
        m.body_pos[1:] = m.body_pos[1:] * s[m.body_parentid[children[1:]], None]
        m.body_ipos[:] = m.body_ipos * s[:, None]
        m.body_inertia[:] = m.body_inertia * s[:, None] ** 2
        g = s[m.geom_bodyid]
        m.geom_pos[:] = m.geom_pos * g[:, None]
        m.geom_size[:] = m.geom_size * g[:, None]
        m.geom_rbound[:] = m.geom_rbound * g
        m.geom_aabb[:] = m.geom_aabb * g[:, None]
        m.site_pos[:] = m.site_pos * s[m.site_bodyid][:, None]
    data = mujoco.MjData(m)
    mujoco.mj_setConst(m, data)
    return m
