"""The native engines that advance a `mjrl.sim.BatchSim` by one control step.

An engine owns the MuJoCo objects of one BatchSim and has five methods:
``start(ok)`` after the BatchSim was set to new states, ``restart(ids, ok)``
after new episodes were started in rows ``ids`` only, ``load(ok)`` to
continue from the BatchSim's current states (``ok``: the episodes that are
not diverged), ``advance(action, ids)`` and ``close()``. ``advance`` returns
the new full-physics states ``[N, nstate]``, the new sensor readings and the
episodes that raised a MuJoCo warning (or None when the engine cannot tell);
the BatchSim flags divergences and keeps the state buffers.

* `RolloutEngine` (``"rollout"``, the default): ``mujoco.rollout.Rollout``.
  Stateless between calls, so the constraint solver's warm start
  (``qacc_warmstart``) is not carried from one control step to the next: each
  control step starts the solver cold. It agrees with a single ``MjData``
  stepped by ``mj_step`` closely, but contact-rich tasks drift apart
  chaotically over hundreds of steps (docs/performance.md). Work is handed out
  in chunks of ``chunk_size`` episodes, which balances load when the cores are
  shared.
* `BatchEngine` (``"batch"``): ``mujoco.batch.Batch``. Each episode is its
  full integration state (warm start and warning counters included), so every
  step is bit-identical to ``mj_step`` on one ``MjData`` at any thread count,
  and MuJoCo's warnings are read per episode.
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import rollout

from mjrl.errors import ConfigError, PluginError
from mjrl.physics_data import INTEGRATION

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL)
QFRC_SPEC = int(mujoco.mjtState.mjSTATE_QFRC_APPLIED)
# MuJoCo warnings that mean the physics of an episode diverged.
DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)


def applied_inputs(task, action: np.ndarray, n: int, nu: int, nv: int):
    """The task's hooks for one control step, held to their contract: the control
    ``[n, nu]`` (``Task.applied_control``) and the forces ``[n, frame_skip, nv]`` or
    None (``Task.applied_force``). A wrong shape, or an exception inside a hook, is
    a `PluginError` naming the task and the hook."""
    hook = "applied_control()"
    try:
        u = np.asarray(task.applied_control(action), dtype=np.float64)
        if u.shape != (n, nu):
            raise PluginError(f"task {task.name!r}: applied_control() returned shape {u.shape}, "
                              f"expected {(n, nu)}")
        hook = "applied_force()"
        force = task.applied_force(n, task.frame_skip)
        if force is not None:
            force = np.asarray(force, dtype=np.float64)
            if force.shape != (n, task.frame_skip, nv):
                raise PluginError(f"task {task.name!r}: applied_force() returned shape "
                                  f"{force.shape}, expected {(n, task.frame_skip, nv)} or None")
    except PluginError:
        raise
    except Exception as exc:
        raise PluginError(f"task {task.name!r}: {hook} raised {type(exc).__name__}: "
                          f"{' '.join(str(exc).split())}") from None
    return u, force


class RolloutEngine:
    """``mujoco.rollout.Rollout`` on a persistent thread pool (no state between calls).

    The task hooks are applied here: the control the actuators receive
    (``Task.applied_control``: actuator failure) and the generalized forces per
    physics substep (``Task.applied_force``: process noise, passed to
    mujoco.rollout as ``mjSTATE_QFRC_APPLIED`` controls).
    """

    def __init__(self, sim):
        self.sim = sim
        m, fs = sim.model, sim.task.frame_skip
        # One thread, or one episode: step on the calling thread (no hand-off).
        threads = sim.nthread if sim.nthread > 1 and sim.n > 1 else 0
        self.datas = [mujoco.MjData(m) for _ in range(max(1, threads))]
        self.pool = rollout.Rollout(nthread=threads)
        self.control = np.zeros((sim.n, fs, m.nu))
        self.state_out = np.zeros((sim.n, fs, sim.nstate))
        self.sensor_out = np.zeros((sim.n, fs, m.nsensordata))

    def start(self, ok: np.ndarray) -> None:
        """Nothing to do: every call starts from the states it is given."""

    def load(self, ok: np.ndarray) -> None:
        """Nothing to do: every call starts from the states it is given."""

    def restart(self, ids: np.ndarray, ok: np.ndarray) -> None:
        """Nothing to do: every call starts from the states it is given."""

    def advance(self, action: np.ndarray, ids: np.ndarray | None):
        """Step every episode, or only episodes ``ids``: rollout is stateless, so
        an episode's step does not depend on which others share the call."""
        sim = self.sim
        control, control_spec = self._control_input(action)  # hooks see all N
        models, x, chunk = sim._models, sim._x, sim.chunk_size
        if ids is not None:
            models, x, control = [models[i] for i in ids], x[ids], control[ids]
            chunk = min(chunk, -(-len(ids) // sim.nthread))
        k = len(x)
        if k:
            self.pool.rollout(
                models, self.datas, x, control, control_spec=control_spec,
                skip_checks=True, nstep=sim.task.frame_skip,
                state=self.state_out[:k], sensordata=self.sensor_out[:k], chunk_size=chunk,
            )
            fields = sim._data_fields
            if fields is not None and fields.stage == "last_substep":
                sim._substep_rows = self._substep_rows(x, control, control_spec, k)
        if ids is None:
            return self.state_out[:, -1], self.sensor_out[:, -1], None
        new_x, new_sensor = sim._x.copy(), sim._sensordata.copy()
        new_x[ids] = self.state_out[:k, -1]
        new_sensor[ids] = self.sensor_out[:k, -1]
        return new_x, new_sensor, None

    def _substep_rows(self, x, control, control_spec, k) -> np.ndarray:
        """Integration states at the start of the last substep of the k episodes just
        rolled out (for `DataFields`): the recorded state, the substep's inputs."""
        sim = self.sim
        fs, nu = sim.task.frame_skip, sim.model.nu
        start = self.state_out[:k, fs - 2] if fs > 1 else x
        qfrc = control[:, -1, nu:] if control_spec & QFRC_SPEC else None
        return sim._data_fields.integration_rows(start, control[:, -1, :nu], qfrc)

    def _control_input(self, action: np.ndarray) -> tuple[np.ndarray, int]:
        sim = self.sim
        task, m = sim.task, sim.model
        u, force = applied_inputs(task, action, sim.n, m.nu, m.nv)
        if force is None:
            self.control[:] = u[:, None, :]
            return self.control, CONTROL_SPEC
        fs = task.frame_skip
        control = np.empty((sim.n, fs, m.nu + m.nv))
        control[:, :, : m.nu] = u[:, None, :]
        control[:, :, m.nu:] = force
        return control, CONTROL_SPEC | QFRC_SPEC

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool = None


class BatchEngine:
    """``mujoco.batch.Batch``: every episode keeps its whole integration state.

    The BatchSim's states are written into the batch's rows (``load``) and read
    back after each step; a reset (``start``) also zeroes the warm start and the
    warning counters. For a task with data fields at ``"last_substep"``, a step
    is ``Batch.rollout`` recording the integration states (the same ``mj_step``
    calls), so `mjrl.physics_data` can replay the last substep exactly.
    """

    def __init__(self, sim):
        try:
            from mujoco import batch
        except ImportError:
            raise ConfigError(f"sim engine 'batch' needs mujoco >= 3.17 (mujoco.batch); "
                              f"mujoco {mujoco.__version__} is installed: upgrade it or "
                              "use engine='rollout'") from None
        self.sim = sim
        self.batch = batch.Batch(sim.model, sim.n, nthread=sim.nthread)
        self.models = None  # the models the batch was last given
        self.views = {k: self.batch.bind(k) for k in ("time", "qpos", "qvel", "act", "ctrl")}
        if sim.model.nsensordata:
            self.views["sensordata"] = self.batch.bind("sensordata")
        self.warn_idx = np.array([int(w) for w in DIVERGENCE_WARNINGS])
        self.new_x = np.zeros_like(sim._x)

    def start(self, ok: np.ndarray) -> None:
        """New episodes: the per-episode models, a cold solver, no warnings, then `load`."""
        sim = self.sim
        if self.models is not sim._models:
            self.batch.set_models(sim._models)
            self.models = sim._models
        self.batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)  # zero warm start, warnings
        self.load(ok)

    def restart(self, ids: np.ndarray, ok: np.ndarray) -> None:
        """New episodes in rows ``ids``: their models, a cold solver and no warnings
        for those rows only, then their states (``ok``: which of ``ids`` are good)."""
        sim = self.sim
        if self.models is not sim._models:
            self.batch.set_models(sim._models)
            self.models = sim._models
        self.batch.reset(ids=ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        rows = np.zeros(sim.n, dtype=bool)
        rows[ids[ok]] = True
        self.load(rows)

    def load(self, ok: np.ndarray) -> None:
        """Write the BatchSim's current states of episodes ``ok`` into the batch."""
        sim = self.sim
        v, x, lay = self.views, sim._x, sim.layout
        v["time"][ok] = sim._time[ok]
        v["qpos"][ok] = x[ok, lay["qpos"]]
        v["qvel"][ok] = x[ok, lay["qvel"]]
        if sim.model.na:
            v["act"][ok] = x[ok, lay["act"]]

    def advance(self, action: np.ndarray, ids: np.ndarray | None):
        sim = self.sim
        task = sim.task
        b, v, lay, x = self.batch, self.views, sim.layout, self.new_x
        u, force = applied_inputs(task, action, sim.n, sim.model.nu, sim.model.nv)
        v["ctrl"][:] = u
        before = b.warning[:, self.warn_idx, 1].copy()
        failed = np.zeros(sim.n, dtype=bool)
        fs = task.frame_skip
        # DataFields replays the last substep from its integration state: recorded
        fields = sim._data_fields
        record = fields is not None and fields.stage == "last_substep"
        k = sim.n if ids is None else len(ids)
        if record:
            rows = np.zeros((k, fs, b.nstate))
            sim._substep_rows = rows[:, fs - 2] if fs > 1 else \
                (b.state if ids is None else b.state[ids]).copy()
        try:
            if ids is not None and not len(ids):
                pass  # every episode is held
            elif force is None and not record:
                b.step(ids=ids, nstep=fs)
            else:  # per-substep qfrc_applied, or the integration states recorded for
                # DataFields; ctrl stays as written into the rows
                if force is not None:
                    force = np.asarray(force, dtype=np.float64)
                    force = force if ids is None else force[ids]
                b.rollout(fs, force, control_spec=QFRC_SPEC, ids=ids,
                          record=(INTEGRATION,) if record else (),
                          out={INTEGRATION: rows} if record else None)
        except mujoco.batch.SimulationError as exc:  # those episodes kept their state
            failed[exc.ids] = True
        if record and force is not None:  # the last substep's applied forces
            sim._substep_rows[:, fields.qfrc_slice] = force[:, -1]
        warned = (b.warning[:, self.warn_idx, 1] != before).any(axis=1) | failed
        x[:, lay["time"].start] = v["time"]
        x[:, lay["qpos"]] = v["qpos"]
        x[:, lay["qvel"]] = v["qvel"]
        if sim.model.na:
            x[:, lay["act"]] = v["act"]
        sensor = v.get("sensordata", sim._sensordata)
        return x, sensor, warned

    def close(self) -> None:
        self.batch = None


# engine name -> class; BatchSim(engine=...) picks one by its name
ENGINES = {"rollout": RolloutEngine, "batch": BatchEngine}
