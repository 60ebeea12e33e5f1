"""The MuJoCo side of a task: its compiled MJCF and the batch `State`.

`load_model` compiles a task's MJCF, found beside the module of the class that
names it (`xml_owner`, `model_dir`: package resources through
`importlib.resources`). `State` holds N episodes' simulator states at one
control step; `forward_states` builds one from positions and velocities with
exact sensors, for resets; `sensor_slices` maps sensor names to their slices;
`coordinate_names`, `actuator_names` and `body_names` name a model's entries
(for a task's observation and action names).
"""

from __future__ import annotations

import importlib.resources
import inspect
import sys
from dataclasses import dataclass, field
from importlib.resources.abc import Traversable
from pathlib import Path

import mujoco
import numpy as np

from mjrl import physics_data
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
        models: per-episode models, or None (all episodes use ``task.model``).
    """

    qpos: np.ndarray
    qvel: np.ndarray
    act: np.ndarray
    sensordata: np.ndarray
    time: np.ndarray
    step: int
    sensor_slices: dict[str, slice] = field(default_factory=dict, repr=False)
    models: list | None = field(default=None, repr=False)
    """Per-episode MjModels (``[N]``) when the physical parameters are randomized
    per episode (task option ``randomize``); None: every episode uses ``task.model``."""
    fields: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    """The task's ``data_fields``, each ``[N, *MjData shape]`` (`mjrl.physics_data`)."""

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

    def data(self, name: str) -> np.ndarray:
        """MjData field ``name`` of every episode, ``[N, *shape]``; the task must
        declare it in ``data_fields``."""
        try:
            return self.fields[name]
        except KeyError:
            declared = ", ".join(self.fields) or "none"
            raise PluginError(
                f"MjData field {name!r} is not among the task's data_fields (declared: "
                f"{declared}); add it to the task's data_fields"
            ) from None


def xml_owner(task) -> type:
    """The class whose ``xml`` a task uses: the first in the MRO that sets it, so a
    subclass in another module or package that inherits a relative ``xml`` finds the
    file beside the class that named it (the task's own class if set on the instance)."""
    if "xml" in vars(task):
        return type(task)
    return next((cls for cls in type(task).__mro__ if "xml" in vars(cls)), type(task))


def model_dir(owner: type) -> Traversable | Path:
    """The folder of the module that defines ``owner``: its package's resources
    (`importlib.resources`, so installed package data is found wherever it lives), or,
    for a module outside any package (a ``--task-file``), the file's directory."""
    module = sys.modules.get(owner.__module__)
    package = getattr(module, "__package__", None)
    if package:
        return importlib.resources.files(package)
    return Path(inspect.getfile(owner)).parent


def load_model(xml: str | Path, owner: type | None = None) -> mujoco.MjModel:
    """Compile an MJCF given as a path or a string.

    Relative paths are resolved against the folder of the module that defines
    ``owner`` (`model_dir`), so a task's XML can sit beside its Python file.
    """
    text = str(xml)
    try:
        if text.lstrip().startswith("<"):
            return mujoco.MjModel.from_xml_string(text)
        path = Path(text)
        if path.is_absolute() or owner is None:
            return _from_xml_path(path)
        with importlib.resources.as_file(model_dir(owner).joinpath(text)) as found:
            return _from_xml_path(Path(found))
    except ValueError as exc:  # mujoco reports XML errors as ValueError
        msg = " ".join(str(exc).split())
        raise PluginError(f"invalid MJCF: {msg}") from None
    except OSError as exc:  # e.g. a path too long for the file system
        raise PluginError(f"cannot read MJCF file {text[:80]!r}: {exc.strerror}") from None


def _from_xml_path(path: Path) -> mujoco.MjModel:
    if not path.exists():
        raise PluginError(f"MJCF file {path} does not exist")
    return mujoco.MjModel.from_xml_path(str(path))


_FREE_QPOS = (".x", ".y", ".z", ".qw", ".qx", ".qy", ".qz")
_FREE_QVEL = (".vx", ".vy", ".vz", ".wx", ".wy", ".wz")
_BALL_QPOS, _BALL_QVEL = (".qw", ".qx", ".qy", ".qz"), (".wx", ".wy", ".wz")


def coordinate_names(model: mujoco.MjModel) -> tuple[list[str], list[str]]:
    """Names of the entries of qpos ``[nq]`` and qvel ``[nv]``, from the joints: a hinge
    or slide joint's name; ``<joint>.x, .y, .z, .qw, .qx, .qy, .qz`` (position) and
    ``<joint>.vx, ..., .wz`` (velocity) for a free joint; ``<joint>.qw, ...`` and
    ``<joint>.wx, ...`` for a ball joint. An unnamed joint is ``joint<j>``."""
    qpos, qvel = [""] * model.nq, [""] * model.nv
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
        kind = int(model.jnt_type[j])
        pos = {0: _FREE_QPOS, 1: _BALL_QPOS}.get(kind, ("",))
        vel = {0: _FREE_QVEL, 1: _BALL_QVEL}.get(kind, ("",))
        qa, va = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
        for k, suffix in enumerate(pos):
            qpos[qa + k] = name + suffix
        for k, suffix in enumerate(vel):
            qvel[va + k] = name + suffix
    return qpos, qvel


def actuator_names(model: mujoco.MjModel) -> list[str]:
    """The actuators' names, ``[nu]`` (``a<j>`` for an unnamed one)."""
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, j) or f"a{j}"
            for j in range(model.nu)]


def body_names(model: mujoco.MjModel) -> list[str]:
    """The bodies' names, ``[nbody]`` (``body<b>`` for an unnamed one)."""
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
            for b in range(model.nbody)]


def sensor_slices(model: mujoco.MjModel) -> dict[str, slice]:
    """Map each named sensor to its slice of ``sensordata``."""
    out = {}
    for i in range(model.nsensor):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i)
        adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
        out[name or f"sensor{i}"] = slice(adr, adr + dim)
    return out


def forward_states(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, step: int,
                   models: list | None = None, data_fields=()) -> State:
    """Build a `State` from positions and velocities, computing sensors exactly.

    Runs ``mj_forward`` once per episode (with episode i's model from
    ``models`` if given); meant for resets, not for stepping. ``data_fields``:
    MjData fields to carry as at an initial state (`mjrl.physics_data`).
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    qvel = np.asarray(qvel, dtype=np.float64)
    n = qpos.shape[0]
    data = physics_data.scratch_data(model)
    sensordata = np.zeros((n, model.nsensordata))
    for i in range(n):
        m = model if models is None else models[i]
        data.qpos[:] = qpos[i]
        data.qvel[:] = qvel[i]
        mujoco.mj_forward(m, data)
        sensordata[i] = data.sensordata
    return State(
        qpos=qpos.copy(),
        qvel=qvel.copy(),
        act=np.zeros((n, model.na)),
        sensordata=sensordata,
        time=np.zeros(n),
        step=step,
        sensor_slices=sensor_slices(model),
        models=models,
        fields=physics_data.initial_fields(model, data_fields, qpos, qvel, models=models)
        if data_fields else {},
    )

