"""`Task`: what a control problem is. This module is mjrl's stable public task API.

A task is a differential equation x' = f(x, a) written as a MuJoCo model
(MJCF), plus

* an initial-state distribution  ``initial_state(rng, n) -> (qpos [n, nq], qvel [n, nv])``,
* an observation model           ``observe(state) -> [N, obs_dim]``,
* a per-step cost                ``cost(state, action) -> [N]``
  (or ``transition_cost(state, action, next_state)`` when the cost depends on
  the step taken, e.g. a forward velocity measured over the control step),
* an optional termination rule   ``terminal(state) -> [N] bool`` (or None),
* a horizon H (control steps), a control time step (``frame_skip`` physics
  steps of the model's timestep) and a discount gamma.

Everything is batched: each method receives a :class:`State` holding N
episodes and returns arrays with a leading N axis. A task never loops over
episodes in Python.

Stable API (kept backwards-compatible): the class attributes ``name``, ``xml``,
``horizon``, ``frame_skip``, ``discount``, ``benchmark``, ``description``,
``goal_joints``, ``data_fields``, ``data_stage``, ``defaults``; the methods
``initial_state``, ``observe``, ``cost``, ``transition_cost``, ``terminal``,
``observation_names``, ``action_names``; the derived ``model``, ``dt``,
``act_dim``, ``obs_dim``, ``action_bounds``, ``terminates``, ``initial_batch``, ``info``,
``validate`` and ``benchmark_return`` (``benchmark_score``, its former name, still works);
and the optional hooks ``applied_control`` and ``applied_force`` that
`BatchSim` calls every control step (the task options in
:mod:`mjrl.task_options` use them for actuator failure and process noise).

Other MjData fields (body poses, contact forces, ...) are declared in
``data_fields`` and read with ``state.data("name")``, evaluated at the stage
``data_stage`` says (`mjrl.physics_data`).

Kinematic quantities may come from MuJoCo sensors declared in the MJCF; read
them with ``state.sensor("name")``. The sensor values follow MuJoCo's
``mj_step`` convention: `BatchSim` returns them as computed in the forward pass
at the start of the last physics substep, so after a step they are one physics
substep (``model.opt.timestep``) stale. Quantities that must be exact at the
new state (most costs) should be computed from ``qpos``/``qvel``, which always
are, or from exact kinematics of ``qpos``.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from mjrl import physics_data
from mjrl.errors import PluginError
from mjrl.model import (
    State,
    actuator_names,
    coordinate_names,
    forward_states,
    load_model,
    xml_owner,
)

__all__ = ["State", "Task"]  # State is part of the task API; it lives in mjrl.model


class Task:
    """Base class for tasks. Subclass it and set the class attributes.

    Class attributes:
        name: registry name, e.g. ``"cartpole-swingup"``.
        xml: the MJCF model, a path (absolute, or relative to the folder of the
            module of the class that sets ``xml``, also for subclasses elsewhere)
            or an MJCF string.
        horizon: H, the number of control steps in an episode.
        frame_skip: physics steps per control step; control dt =
            ``frame_skip * model.opt.timestep``.
        total_mass: if set, the compiled model's masses and inertias are scaled
            so the bodies weigh this much in all (``mj_setTotalmass`` and
            ``mj_setConst``): what MJCF's deprecated ``settotalmass`` compiler
            attribute did, without its warning at every load.
        discount: gamma in [0, 1]; 1 means the plain finite-horizon sum.
        benchmark: name of the published benchmark this task mirrors, or None.
        description: one line for ``mjrl tasks``.
        goal_joints: names of joints that only hold a goal (e.g. a target
            body on two slide joints, sampled by ``initial_state`` and never
            moved by any force). Process noise leaves them alone.
        defaults: tuned training defaults, TrainConfig options by name (e.g.
            ``{"lr": 0.01, "iterations": 30}``), applied as ``tasks/<task>.toml``
            is for a built-in task; a ``<task>.toml`` beside the class's module
            overrides them (`mjrl.config.task_default_layers`).
        thread_safe: True (default) when the hooks are pure functions of their
            arguments, as they should be: then the sampler runs blocks of
            episodes on several threads at once (`mjrl.sim` lanes). Set it to
            False if a hook keeps state between calls (e.g. draws from a
            generator held by the task); the task is then sampled in one lane.
        data_fields: MjData fields the hooks read with ``state.data(name)``,
            e.g. ``("xpos", "cfrc_ext")``; computed natively for every episode
            after every control step and at the initial states.
        data_stage: when they are evaluated: ``"new_state"`` (at the state after
            the control step, position and velocity stages, as dm_control) or
            ``"last_substep"`` (as ``mj_step`` leaves them, followed by
            ``mj_rnePostConstraint``, as gymnasium); see `mjrl.physics_data`.

    ``act_dim`` defaults to the model's actuator count; a task may set it as a
    class attribute to declare the action size it expects, and `validate`
    then checks that the model agrees.
    """

    name: str = ""
    xml: str | Path = ""
    horizon: int = 1000
    frame_skip: int = 1
    total_mass: float | None = None
    discount: float = 0.99
    benchmark: str | None = None
    description: str = ""
    goal_joints: tuple[str, ...] = ()
    defaults: dict = {}  # read only: a subclass sets its own dict
    thread_safe: bool = True
    data_fields: tuple[str, ...] = ()
    data_stage: str = "new_state"

    # --- the model -------------------------------------------------------
    @cached_property
    def model(self) -> mujoco.MjModel:
        """The compiled MuJoCo model (x' = f(x, a))."""
        model = load_model(self.xml, xml_owner(self))
        if self.total_mass is not None:
            mujoco.mj_setTotalmass(model, float(self.total_mass))
            mujoco.mj_setConst(model, mujoco.MjData(model))
        return model

    @cached_property
    def dt(self) -> float:
        """Control time step in seconds (read once: hooks use it every step)."""
        return float(self.frame_skip * self.model.opt.timestep)

    @property
    def act_dim(self) -> int:
        return int(self.model.nu)

    @cached_property
    def obs_dim(self) -> int:
        state = self.initial_batch(np.random.default_rng(0), 1)
        return int(np.asarray(self.observe(state)).shape[-1])

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Actuator ``ctrlrange`` as (low, high), each ``[nu]``; +-inf if unlimited."""
        m = self.model
        low = np.full(m.nu, -np.inf)
        high = np.full(m.nu, np.inf)
        limited = m.actuator_ctrllimited.astype(bool)
        low[limited] = m.actuator_ctrlrange[limited, 0]
        high[limited] = m.actuator_ctrlrange[limited, 1]
        return low, high

    # --- the problem ---------------------------------------------------------
    def initial_state(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Sample n initial states. Returns ``(qpos [n, nq], qvel [n, nv])``.

        The default is the model's ``qpos0`` and zero velocity, without noise.
        """
        m = self.model
        return np.tile(m.qpos0, (n, 1)), np.zeros((n, m.nv))

    def observe(self, state: State) -> np.ndarray:
        """Observation ``[N, obs_dim]``. Default: the full state (qpos, qvel)."""
        return np.concatenate([state.qpos, state.qvel], axis=1)

    def cost(self, state: State, action: np.ndarray) -> np.ndarray:
        """Instantaneous cost c(x_h, a_h), ``[N]``."""
        raise NotImplementedError(f"task {self.name!r} defines no cost()")

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        """Cost of the control step from ``state`` under ``action`` to ``next_state``.

        Defaults to ``cost(state, action)``. Override this instead of ``cost``
        when the cost is measured over the step (as gymnasium's rewards are).
        """
        return self.cost(state, action)

    def terminal(self, state: State) -> np.ndarray | None:
        """Which episodes have terminated in ``state``, ``[N]`` bool, or None (never)."""
        return None

    @property
    def terminates(self) -> bool:
        """Whether episodes can end before H: the task defines ``terminal``."""
        return type(self).terminal is not Task.terminal

    # --- names, for recordings ----------------------------------------------------
    def observation_names(self) -> list[str] | None:
        """Names of the observation's entries, ``obs_dim`` strings (recordings label
        the observation series with them), or None when the task declares none
        (recordings then say o0, o1, ...). The default observation (qpos, qvel) is
        named by its joints: ``qpos[<joint>]``, ``qvel[<joint>]`` (`coordinate_names`).
        A task that overrides `observe` overrides this too; names inherited from a
        class before it redefined `observe` are checked by `validate` only if they
        fit, and a recording uses them only if there is one per entry."""
        if type(self).observe is not Task.observe:
            return None
        qpos, qvel = coordinate_names(self.model)
        return [f"qpos[{n}]" for n in qpos] + [f"qvel[{n}]" for n in qvel]

    def action_names(self) -> list[str]:
        """Names of the action's entries, ``act_dim`` strings: the actuators' names."""
        return actuator_names(self.model)

    # --- optional hooks, called by BatchSim every control step ------------------
    def applied_control(self, action: np.ndarray) -> np.ndarray:
        """The control ``[N, nu]`` the actuators receive for the policy's ``action``.

        Default: the action itself. Costs still see the policy's action.
        """
        return action

    def applied_force(self, n: int, substeps: int) -> np.ndarray | None:
        """Generalized forces ``[n, substeps, nv]`` (``qfrc_applied``) for each
        physics substep of the coming control step, or None for none (default)."""
        return None

    # --- helpers ---------------------------------------------------------------
    def initial_batch(self, rng: np.random.Generator, n: int) -> State:
        """Sample initial states and run the forward pass once: a ready `State`."""
        qpos, qvel = self.checked_initial_state(rng, n)
        return forward_states(self.model, qpos, qvel, step=0, data_fields=self.data_fields)

    def checked_initial_state(self, rng: np.random.Generator, n: int
                              ) -> tuple[np.ndarray, np.ndarray]:
        """`initial_state` held to the contract for this ``n`` (training asks for one
        episode at a time, validation for two): ``qpos [n, nq]`` and ``qvel [n, nv]``,
        finite. A fault, or an exception inside it, is a `PluginError` naming the task."""
        try:
            qpos, qvel = self.initial_state(rng, n)
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(f"task {self.name!r}: initial_state() raised "
                              f"{type(exc).__name__}: {exc} (for {n} episodes)") from None
        m = self.model
        out = []
        for what, arr, shape in (("qpos", qpos, (n, m.nq)), ("qvel", qvel, (n, m.nv))):
            try:
                arr = np.asarray(arr, dtype=np.float64)
            except (TypeError, ValueError):
                raise PluginError(f"task {self.name!r}: initial_state() returned {what} of "
                                  f"type {type(arr).__name__}, not a numeric array") from None
            if arr.shape != shape:
                raise PluginError(f"task {self.name!r}: initial_state() returned {what} of "
                                  f"shape {arr.shape}, expected {shape}")
            if not np.isfinite(arr).all():
                raise PluginError(f"task {self.name!r}: initial_state() returned non-finite "
                                  f"{what}")
            out.append(arr)
        return out[0], out[1]

    def benchmark_return(self, episode_cost: np.ndarray, episode_length: np.ndarray):
        """The mirrored benchmark's return of each episode, ``[N]``, or None.

        ``episode_cost`` and ``episode_length`` are ``[N]``. Mirrors of a
        published benchmark override this (gymnasium: ``-cost``; dm_control:
        ``length - cost``), so reports can show the published return next to
        the cost (``score_mean`` in ``metrics.jsonl``).
        """
        return None

    def benchmark_score(self, episode_cost: np.ndarray, episode_length: np.ndarray):
        """`benchmark_return` under its former name, for tasks and callers written
        against it (a subclass may still override this one; see `__init_subclass__`)."""
        return self.benchmark_return(episode_cost, episode_length)

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        # A task that overrides the former name `benchmark_score` defines its return.
        own = vars(cls)
        if "benchmark_score" in own and "benchmark_return" not in own:
            cls.benchmark_return = own["benchmark_score"]

    def goal_dofs(self) -> np.ndarray:
        """Indices into qvel of the ``goal_joints``' degrees of freedom."""
        m = self.model
        out = []
        for joint in self.goal_joints:
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)
            if j < 0:
                raise PluginError(f"task {self.name!r}: goal joint {joint!r} is not in the model")
            adr = int(m.jnt_dofadr[j])
            width = {0: 6, 1: 3}.get(int(m.jnt_type[j]), 1)  # free, ball, slide/hinge
            out.extend(range(adr, adr + width))
        return np.array(out, dtype=int)

    def validate(self, n: int = 2) -> Task:
        """Check the task against the Task contract on a tiny batch of ``n`` episodes.

        Compiles the model; checks ``act_dim`` against the model's actuators,
        the shapes of ``initial_state``; steps the batch once with random
        actions and checks that ``observe``, the cost and ``terminal`` return
        finite arrays of the right shapes. Raises `PluginError` naming the
        task and the fault; returns the task.
        """
        def fail(msg: str):
            raise PluginError(f"task {self.name!r}: {msg}")

        def call(what: str, fn, *args):
            try:
                return fn(*args)
            except PluginError:
                raise
            except Exception as exc:
                fail(f"{what} raised {type(exc).__name__}: {exc}")

        if not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            fail(f"horizon = {self.horizon!r} must be a positive integer")
        if not isinstance(self.frame_skip, (int, np.integer)) or self.frame_skip < 1:
            fail(f"frame_skip = {self.frame_skip!r} must be a positive integer")
        if not 0.0 <= float(self.discount) <= 1.0:
            fail(f"discount = {self.discount!r} must lie in [0, 1]")
        try:
            m = self.model
        except PluginError as exc:
            fail(str(exc))
        if self.act_dim != m.nu:
            fail(f"declares act_dim = {self.act_dim} but its model has {m.nu} actuator(s); "
                 "make act_dim match the MJCF <actuator> block")
        if m.nu < 1:
            fail("its model has no actuators; add an <actuator> to the MJCF")
        if self.data_fields:
            physics_data.check(self)
        rng = np.random.default_rng(0)
        self.checked_initial_state(rng, n)
        state = call("initial_batch()", self.initial_batch, np.random.default_rng(0), n)
        obs = self._check_array("observe()", call("observe()", self.observe, state), None, n)
        low, high = self.action_bounds
        action = rng.uniform(np.where(np.isfinite(low), low, -1.0),
                             np.where(np.isfinite(high), high, 1.0), size=(n, m.nu))
        next_state = call("stepping the model", _step_states, self, state, action)
        cost_name = ("transition_cost()" if type(self).transition_cost is not Task.transition_cost
                     else "cost()")
        self._check_array(cost_name, call(cost_name, self.transition_cost, state, action,
                                          next_state), (n,), n)
        done = call("terminal()", self.terminal, next_state)
        if done is not None and np.shape(done) != (n,):
            fail(f"terminal() returned shape {np.shape(done)}, expected ({n},) or None")
        self._check_array("observe()", call("observe()", self.observe, next_state),
                          obs.shape, n)
        names = call("observation_names()", self.observation_names)
        if names is not None and not self._names_predate_observe() and (
                len(names) != obs.shape[1] or not all(isinstance(x, str) for x in names)):
            fail(f"observation_names() gave {len(names)} entries for an observation of "
                 f"size {obs.shape[1]}; give one string per entry, or None")
        return self

    def _names_predate_observe(self) -> bool:
        """Whether `observation_names` comes from a base class of the class that defines
        `observe`: names declared for an observation a subclass then redefined. They
        are not checked (a recording whose names do not fit says o0, o1, ...)."""
        mro = type(self).__mro__
        observe = next(c for c in mro if "observe" in vars(c))
        names = next(c for c in mro if "observation_names" in vars(c))
        return observe is not names and issubclass(observe, names)

    def _check_array(self, what: str, value, shape: tuple | None, n: int) -> np.ndarray:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise PluginError(f"task {self.name!r}: {what} returned {type(value).__name__}, "
                              "not a numeric array") from None
        if shape is None and (arr.ndim != 2 or arr.shape[0] != n):
            raise PluginError(f"task {self.name!r}: {what} returned shape {arr.shape}, "
                              f"expected ({n}, obs_dim)")
        if shape is not None and arr.shape != shape:
            raise PluginError(f"task {self.name!r}: {what} returned shape {arr.shape}, "
                              f"expected {shape}")
        if not np.isfinite(arr).all():
            raise PluginError(f"task {self.name!r}: {what} returned non-finite values "
                              f"({arr.ravel()[~np.isfinite(arr.ravel())][:3].tolist()})")
        return arr

    def info(self) -> dict:
        """Plain-data summary used by ``mjrl tasks`` and the run config."""
        return {
            "name": self.name,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "horizon": self.horizon,
            "dt": self.dt,
            "discount": self.discount,
            "benchmark": self.benchmark,
            "description": self.description,
        }


def _step_states(task: Task, state: State, action: np.ndarray) -> State:
    """Advance a small batch one control step with plain ``mj_step`` (for `validate`)."""
    n = state.n
    control = np.asarray(task.applied_control(action), dtype=np.float64).reshape(n, -1)
    force = task.applied_force(n, task.frame_skip)
    models = state.models or [task.model] * n
    qpos, qvel = state.qpos.copy(), state.qvel.copy()
    names = tuple(task.data_fields)
    if names:
        fields = physics_data.empty_fields(task.model, names, n)
    for i, m in enumerate(models):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.ctrl[:] = state.qpos[i], state.qvel[i], control[i]
        for k in range(task.frame_skip):
            if force is not None:
                d.qfrc_applied[:] = force[i, k]
            mujoco.mj_step(m, d)
        qpos[i], qvel[i] = d.qpos, d.qvel
        if names:
            physics_data.read_after_step(m, d, names, task.data_stage, fields, i)
    out = forward_states(task.model, qpos, qvel, step=state.step + 1, models=state.models)
    if names:
        out.fields = fields
    return out
