"""`Task`: what a control problem is.

A task is a differential equation x' = f(x, a) written as a MuJoCo model
(MJCF), plus

* an initial-state distribution  ``initial_state(rng, n) -> (qpos, qvel)``,
* an observation model           ``observe(state) -> [N, obs_dim]``,
* a per-step cost                ``cost(state, action) -> [N]``
  (or ``transition_cost(state, action, next_state)`` when the cost depends on
  the step taken, e.g. a forward velocity measured over the control step),
* an optional termination rule   ``terminal(state) -> [N] bool``,
* a horizon H (control steps), a control time step (``frame_skip`` physics
  steps of the model's timestep) and a discount.

Everything is batched: each method receives a :class:`State` holding N
episodes and returns arrays with a leading N axis. A task never loops over
episodes in Python.

Kinematic quantities come from MuJoCo sensors declared in the MJCF; read them
with ``state.sensor("name")``. The sensor values follow MuJoCo's ``mj_step``
convention: they are computed in the forward pass at the start of the last
physics substep. Quantities that must be exact at the new state (most costs)
should be computed from ``qpos``/``qvel``, which always are.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from mjrl.errors import PluginError


@dataclass
class State:
    """A batch of N simulator states at one control step.

    Attributes:
        qpos: generalized positions, ``[N, nq]`` float64.
        qvel: generalized velocities, ``[N, nv]`` float64.
        act: actuator activations, ``[N, na]`` float64.
        sensordata: all sensor readings, ``[N, nsensordata]`` float64.
        time: simulation time in seconds, ``[N]``.
        step: the control step index h (0-based) shared by the batch.
    """

    qpos: np.ndarray
    qvel: np.ndarray
    act: np.ndarray
    sensordata: np.ndarray
    time: np.ndarray
    step: int
    sensor_slices: dict[str, slice] = field(default_factory=dict, repr=False)

    @property
    def n(self) -> int:
        return self.qpos.shape[0]

    def sensor(self, name: str) -> np.ndarray:
        """Readings of the named MJCF sensor, ``[N, dim]``."""
        try:
            return self.sensordata[:, self.sensor_slices[name]]
        except KeyError:
            known = ", ".join(sorted(self.sensor_slices)) or "none"
            raise PluginError(
                f"no sensor named {name!r} in the model (sensors: {known}); "
                "declare it in the MJCF <sensor> block"
            ) from None


class Task:
    """Base class for tasks. Subclass it and set the class attributes.

    Class attributes:
        name: registry name, e.g. ``"cartpole-swingup"``.
        xml: the MJCF model, a path (absolute, or relative to the module
            defining the task) or an MJCF string.
        horizon: H, the number of control steps in an episode.
        frame_skip: physics steps per control step; control dt =
            ``frame_skip * model.opt.timestep``.
        discount: gamma in [0, 1]; 1 means the plain finite-horizon sum.
        benchmark: name of the published benchmark this task mirrors, or None.
        description: one line for ``mjrl tasks``.
    """

    name: str = ""
    xml: str | Path = ""
    horizon: int = 1000
    frame_skip: int = 1
    discount: float = 0.99
    benchmark: str | None = None
    description: str = ""

    # --- the model -------------------------------------------------------
    @cached_property
    def model(self) -> mujoco.MjModel:
        """The compiled MuJoCo model (x' = f(x, a))."""
        return load_model(self.xml, type(self))

    @property
    def dt(self) -> float:
        """Control time step in seconds."""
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

    # --- helpers ---------------------------------------------------------------
    def initial_batch(self, rng: np.random.Generator, n: int) -> State:
        """Sample initial states and run the forward pass once: a ready `State`."""
        qpos, qvel = self.initial_state(rng, n)
        return forward_states(self.model, qpos, qvel, step=0)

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


def load_model(xml: str | Path, owner: type | None = None) -> mujoco.MjModel:
    """Compile an MJCF given as a path or a string.

    Relative paths are resolved against the directory of the module that
    defines ``owner``, so a task's XML can sit beside its Python file.
    """
    text = str(xml)
    try:
        if text.lstrip().startswith("<"):
            return mujoco.MjModel.from_xml_string(text)
        path = Path(text)
        if not path.is_absolute() and owner is not None:
            import inspect

            module_file = inspect.getfile(owner)
            path = Path(module_file).parent / path
        if not path.exists():
            raise PluginError(f"MJCF file {path} does not exist")
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:  # mujoco reports XML errors as ValueError
        msg = " ".join(str(exc).split())
        raise PluginError(f"invalid MJCF: {msg}") from None
    except OSError as exc:  # e.g. a path too long for the file system
        raise PluginError(f"cannot read MJCF file {text[:80]!r}: {exc.strerror}") from None


def sensor_slices(model: mujoco.MjModel) -> dict[str, slice]:
    """Map each named sensor to its slice of ``sensordata``."""
    out = {}
    for i in range(model.nsensor):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i)
        adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
        out[name or f"sensor{i}"] = slice(adr, adr + dim)
    return out


def forward_states(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, step: int) -> State:
    """Build a `State` from positions and velocities, computing sensors exactly.

    Runs ``mj_forward`` once per episode; meant for resets, not for stepping.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    qvel = np.asarray(qvel, dtype=np.float64)
    n = qpos.shape[0]
    data = mujoco.MjData(model)
    sensordata = np.zeros((n, model.nsensordata))
    for i in range(n):
        data.qpos[:] = qpos[i]
        data.qvel[:] = qvel[i]
        mujoco.mj_forward(model, data)
        sensordata[i] = data.sensordata
    return State(
        qpos=qpos.copy(),
        qvel=qvel.copy(),
        act=np.zeros((n, model.na)),
        sensordata=sensordata,
        time=np.zeros(n),
        step=step,
        sensor_slices=sensor_slices(model),
    )
