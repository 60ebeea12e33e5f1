"""MjData fields for task hooks: ``Task.data_fields``, read with ``state.data(name)``.

`mujoco.rollout` returns only the state and the sensors. A task whose
observation or cost needs other MjData fields (gymnasium's Ant and Humanoid read
``cfrc_ext``, ``cinert``, ``cvel``, ``qfrc_actuator``; dm_control's suite reads
body positions and orientations) declares them::

    class Ant(Task):
        data_fields = ("xpos", "cfrc_ext")   # MjData field names
        data_stage = "last_substep"          # or "new_state" (the default)

and its hooks read ``state.data("cfrc_ext")``: ``[N, *MjData shape]``
(``[N, nbody, 6]`` here), float64 for every physical quantity (the MjData type:
integer for counts such as ``ncon``). Tasks that declare no fields pay nothing:
`BatchSim` then never builds a `DataFields`.

When the fields are evaluated, for every episode after every control step:

``"new_state"`` (default)
    at the state after the control step, with the position- and
    velocity-dependent stages computed there: what dm_control's
    ``Physics.step`` leaves (``mj_step2``, ``mj_step`` ..., ``mj_step1``), so
    ``xpos``, ``xmat``, ``subtree_com``, ``site_xpos`` and the position and
    velocity sensors are current. In ``sensordata`` the acceleration-dependent
    sensors keep the values of the last substep's forward pass, as there.
    Fields of the acceleration stage (``qacc``, ``qfrc_actuator``,
    ``cfrc_ext``, ...) are not computed at the new state, so a task cannot
    declare them at this stage.
``"last_substep"``
    as ``mj_step`` leaves MjData after the control step's last substep,
    followed by ``mj_rnePostConstraint`` (``cacc``, ``cfrc_int``,
    ``cfrc_ext``): what gymnasium's ``MujocoEnv`` reads after
    ``do_simulation``. The derived fields come from the last substep's forward
    passes (with RK4, the fourth stage's, at an intermediate state), not from
    the new state.

At initial states (``Task.initial_batch``, ``forward_states``, or a `State`
given to ``BatchSim.set_state`` without fields) the fields are those of
``mj_forward`` at the state on a freshly reset MjData: what gymnasium's reset
(``mj_resetData``, ``set_state``) and dm_control's ``reset_context`` leave.
``cacc``, ``cfrc_int`` and ``cfrc_ext`` are then zero unless a sensor of the
model needs them (gymnasium's Ant and Humanoid observe zeros there after a
reset). ``subtree_linvel`` and ``subtree_angmom``, which MuJoCo computes only
when a sensor needs them, are always computed (``mj_subtreeVel``).

How they are computed (both `BatchSim` engines, lanes, held episodes):

* ``"new_state"``: the new states are loaded into a `mujoco.batch.Batch` of
  the task's model(s), which computes the position and velocity stages
  natively on the simulator's threads (``Batch.forward(stage=mjSTAGE_VEL)``).
* ``"last_substep"``: the last substep is replayed from the full integration
  state at its start (``mjSTATE_INTEGRATION``, solver warm start included) in
  such a Batch (``Batch.step``), so every derived field is the one ``mj_step``
  left. ``mj_rnePostConstraint`` needs the substep's contacts, which no batched
  call returns, so when ``cacc``, ``cfrc_int``, ``cfrc_ext``,
  ``subtree_linvel`` or ``subtree_angmom`` are declared, the replay runs
  ``mj_step`` (and ``mj_rnePostConstraint`` / ``mj_subtreeVel``) per episode
  instead, on one MjData per simulator thread; MuJoCo releases the GIL in
  those calls, so the threads step in parallel and hold the GIL only to copy
  the fields out.
* The batch engine records the integration state before the last substep
  (``Batch.rollout(..., record=(mjSTATE_INTEGRATION,))`` instead of
  ``Batch.step``; the same ``mj_step`` calls), so the fields are bit-identical
  to those of one MjData stepped by ``mj_step`` (+ ``mj_rnePostConstraint``).
  The rollout engine returns the state after each substep but not the
  solver's warm start, so its replay starts the constraint solver cold (as
  the rollout engine starts every control step): positions and velocities
  are exact, and the constraint-dependent fields (contact forces, and through
  RK4's stages the velocity-dependent ones) agree with ``mj_step``'s to the
  solver's convergence, the same precision to which the rollout engine's own
  states agree with ``mj_step``'s.
* Held and diverged episodes keep their fields, as they keep their state.

The cost per control step is about one substep's physics per episode for
``"last_substep"`` and one position/velocity pass for ``"new_state"``
(docs/performance.md).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from mjrl.errors import PluginError

STAGES = ("new_state", "last_substep")
INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION
FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
# Fields MuJoCo evaluates lazily, only for the sensors that need them: computed
# explicitly here (mj_rnePostConstraint, mj_subtreeVel), per episode.
RNE_POST_FIELDS = frozenset({"cacc", "cfrc_int", "cfrc_ext"})
SUBTREE_VEL_FIELDS = frozenset({"subtree_linvel", "subtree_angmom"})
PER_EPISODE_FIELDS = RNE_POST_FIELDS | SUBTREE_VEL_FIELDS
# Computed in the acceleration stage (mj_fwdActuation, mj_fwdAcceleration,
# mj_fwdConstraint, the integrator): not current at "new_state".
ACCELERATION_FIELDS = frozenset({
    "act_dot", "actuator_force", "qfrc_actuator", "qfrc_smooth", "qacc_smooth",
    "qfrc_constraint", "qacc", "qH", "qHDiagInv", "qDeriv", "qLU", "solver_niter",
    "solver_nnz"}) | RNE_POST_FIELDS
# Parts of the state or inputs of a step (State has qpos, qvel, act, time; the
# hooks see the action), and fields mj_step never computes.
NOT_DECLARABLE = frozenset({
    "time", "qpos", "qvel", "act", "history", "plastic", "qacc_warmstart", "plugin_state",
    "ctrl", "qfrc_applied", "xfrc_applied", "eq_active", "mocap_pos", "mocap_quat",
    "userdata", "plugin", "plugin_data", "qfrc_inverse", "solver_fwdinv", "energy"})


def declarable_fields() -> frozenset[str]:
    """The MjData field names a task may declare in ``data_fields``."""
    from mujoco import batch

    return frozenset(batch.DATA_FIELDS) - NOT_DECLARABLE


def check(task) -> tuple[tuple[str, ...], str]:
    """A task's ``(data_fields, data_stage)``, validated; raises `PluginError`."""
    names = tuple(getattr(task, "data_fields", ()) or ())
    stage = getattr(task, "data_stage", "new_state")
    where = f"task {getattr(task, 'name', '?')!r}"
    if stage not in STAGES:
        raise PluginError(f"{where}: data_stage = {stage!r} is invalid; choose one of "
                          + ", ".join(STAGES))
    if any(not isinstance(name, str) for name in names):
        raise PluginError(f"{where}: data_fields must be MjData field names (strings), "
                          f"got {names!r}")
    if len(set(names)) != len(names):
        raise PluginError(f"{where}: data_fields {names!r} names a field twice")
    known = declarable_fields()
    for name in names:
        if name in NOT_DECLARABLE:
            raise PluginError(f"{where}: data field {name!r} cannot be declared: it is part "
                              "of the state or an input of the step (State has qpos, qvel, "
                              "act and time; the hooks see the action) or mj_step never "
                              "computes it")
        if name not in known:
            raise PluginError(f"{where}: {name!r} is not an MjData field that can be read "
                              "per episode (e.g. xpos, xmat, cinert, cvel, cfrc_ext, "
                              "qfrc_actuator, site_xpos, subtree_com, sensordata)")
        if stage == "new_state" and name in ACCELERATION_FIELDS:
            raise PluginError(f"{where}: data field {name!r} belongs to the acceleration "
                              "stage, which is not computed at the new state; declare "
                              "data_stage = 'last_substep' to read it as mj_step leaves it")
    return names, stage


def field_shapes(model: mujoco.MjModel, names) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Shape and dtype of each named MjData field of ``model`` (one episode), read off
    the thread's `scratch_data` (a new MjData of the humanoid costs about 0.5 ms, and
    every slot restart asks)."""
    data = scratch_data(model)
    out = {}
    for name in names:
        value = np.asarray(getattr(data, name))
        out[name] = (value.shape, value.dtype)
    return out


def empty_fields(model: mujoco.MjModel, names, n: int) -> dict[str, np.ndarray]:
    """Zeroed ``[n, *shape]`` arrays of the named fields."""
    return {name: np.zeros((n, *shape), dtype=dtype)
            for name, (shape, dtype) in field_shapes(model, names).items()}


def copy_fields(data: mujoco.MjData, out: dict[str, np.ndarray], i: int) -> None:
    """Episode ``i``'s row of each array in ``out`` from ``data``."""
    for name, arr in out.items():
        arr[i] = getattr(data, name)


def compute_lazy(model: mujoco.MjModel, data: mujoco.MjData, names, after_step: bool) -> None:
    """The lazily evaluated fields among ``names``: ``mj_rnePostConstraint`` after a
    step (gymnasium's call; at an initial state mj_forward's values are kept) and
    ``mj_subtreeVel``."""
    if after_step and RNE_POST_FIELDS.intersection(names):
        mujoco.mj_rnePostConstraint(model, data)
    if SUBTREE_VEL_FIELDS.intersection(names):
        mujoco.mj_subtreeVel(model, data)


_scratch = threading.local()


def scratch_data(model: mujoco.MjModel) -> mujoco.MjData:
    """An MjData of ``model`` for this thread, made once and reset to its defaults at
    every call (as a new one would be: the solver's warm start included), so a
    reset (every episode start, with every slot busy) need not allocate one."""
    cached = getattr(_scratch, "pair", None)
    if cached is None or cached[0] is not model:
        cached = _scratch.pair = (model, mujoco.MjData(model))
    else:
        mujoco.mj_resetData(model, cached[1])
    return cached[1]


def initial_fields(model: mujoco.MjModel, names, qpos: np.ndarray, qvel: np.ndarray,
                   act: np.ndarray | None = None, time: np.ndarray | None = None,
                   models: list | None = None) -> dict[str, np.ndarray]:
    """The named fields at initial states: ``mj_forward`` at each state on a reset
    MjData (episode i on ``models[i]`` if given), ``[n, *shape]`` each."""
    n = len(qpos)
    out = empty_fields(model, names, n)
    data = scratch_data(model)
    for i in range(n):
        m = model if models is None else models[i]
        mujoco.mj_resetData(m, data)
        data.qpos[:] = qpos[i]
        data.qvel[:] = qvel[i]
        if act is not None and model.na:
            data.act[:] = act[i]
        if time is not None:
            data.time = float(np.asarray(time).reshape(n)[i])
        mujoco.mj_forward(m, data)
        compute_lazy(m, data, names, after_step=False)
        copy_fields(data, out, i)
    return out


def read_after_step(model: mujoco.MjModel, data: mujoco.MjData, names, stage: str,
                    out: dict[str, np.ndarray], i: int) -> None:
    """Episode ``i``'s fields from an MjData just stepped by ``mj_step``: the
    definition the batched computation reproduces (``Task.validate`` uses it)."""
    if stage == "new_state":
        mujoco.mj_step1(model, data)
    compute_lazy(model, data, names, after_step=stage == "last_substep")
    copy_fields(data, out, i)


def state_components(model: mujoco.MjModel, spec: int) -> dict[int, slice]:
    """Slices of each mjtState component (by bit) inside a state vector of ``spec``."""
    out, offset, bit = {}, 0, 1
    while bit <= int(spec):
        if int(spec) & bit:
            size = mujoco.mj_stateSize(model, bit)
            out[bit] = slice(offset, offset + size)
            offset += size
        bit <<= 1
    return out


class DataFields:
    """The declared fields of N episodes of a `BatchSim`, updated every control step.

    Two buffers, swapped at each step, so the arrays handed out with
    ``BatchSim.state(copy=False)`` stay valid until the step after next, as
    the state views do.

    Args:
        task: the task (``data_fields``, ``data_stage``, ``model``).
        n: episodes.
        nthread: threads for the batched and per-episode computations.
    """

    def __init__(self, task, n: int, nthread: int = 1):
        self.names, self.stage = check(task)
        self.model = task.model
        self.n, self.nthread = int(n), max(1, int(nthread))
        self._bufs = [empty_fields(self.model, self.names, self.n) for _ in range(2)]
        self.current = self._bufs[0]
        self.models: list | None = None
        self.per_episode = bool(PER_EPISODE_FIELDS.intersection(self.names))
        m = self.model
        self.nintegration = mujoco.mj_stateSize(m, INTEGRATION)
        full, integ = state_components(m, FULLPHYSICS), state_components(m, INTEGRATION)
        # FULLPHYSICS components inside an mjSTATE_INTEGRATION row
        self._full_to_integration = [(full[bit], integ[bit]) for bit in full]
        self.ctrl_slice = integ[int(mujoco.mjtState.mjSTATE_CTRL)]
        self.qfrc_slice = integ[int(mujoco.mjtState.mjSTATE_QFRC_APPLIED)]
        data = mujoco.MjData(m)
        self._template = np.zeros(self.nintegration)  # a reset MjData's integration state
        mujoco.mj_getState(m, data, self._template, INTEGRATION)
        if "sensordata" in self.names and self.stage == "new_state":
            stage = np.repeat(m.sensor_needstage, m.sensor_dim)
            self._acc_sensors = np.flatnonzero(stage == int(mujoco.mjtStage.mjSTAGE_ACC))
        else:
            self._acc_sensors = np.zeros(0, dtype=int)
        self._batch = self._bound = self._batch_models = None
        self._datas = self._executor = None

    # --- episodes, models, initial states --------------------------------------
    def set_models(self, models: list | None) -> None:
        """Per-episode models (``[n]``), or None for the task's model."""
        self.models = None if models is None else list(models)

    def set_state(self, state) -> None:
        """The fields of ``state``'s episodes: its own if it carries them all,
        else computed as at an initial state."""
        given = getattr(state, "fields", None) or {}
        current = self.current
        if all(name in given and np.shape(given[name]) == current[name].shape
               for name in self.names):
            for name in self.names:
                current[name][...] = given[name]
            return
        fresh = initial_fields(self.model, self.names, state.qpos, state.qvel,
                               state.act, state.time, self.models)
        for name in self.names:
            current[name][...] = fresh[name]

    def set_rows(self, ids: np.ndarray, state) -> None:
        """Episodes ``ids`` take the fields of ``state`` (``[len(ids)]``, new episodes):
        its own if it carries them all, else computed as at an initial state."""
        given = getattr(state, "fields", None) or {}
        if not all(name in given and len(given[name]) == len(ids) for name in self.names):
            models = None if self.models is None else [self.models[i] for i in ids]
            given = initial_fields(self.model, self.names, state.qpos, state.qvel,
                                   state.act, state.time, models)
        for name in self.names:
            self.current[name][ids] = given[name]

    def assign(self, lo: int, hi: int, fields: dict[str, np.ndarray]) -> None:
        """Episodes lo..hi take ``fields`` (a lane's current fields)."""
        for name in self.names:
            self.current[name][lo:hi] = fields[name]

    def view(self, copy: bool) -> dict[str, np.ndarray]:
        if copy:
            return {name: arr.copy() for name, arr in self.current.items()}
        return dict(self.current)

    # --- after a control step -------------------------------------------------
    def integration_rows(self, x_full: np.ndarray, ctrl: np.ndarray,
                         qfrc: np.ndarray | None) -> np.ndarray:
        """mjSTATE_INTEGRATION rows ``[k, nint]`` from FULLPHYSICS rows, the controls
        and applied forces of the substep, the rest as a reset MjData has them
        (zero solver warm start): the rollout engine's substep inputs."""
        rows = np.repeat(self._template[None], len(x_full), axis=0)
        for full, integ in self._full_to_integration:
            rows[:, integ] = x_full[:, full]
        rows[:, self.ctrl_slice] = ctrl
        if qfrc is not None:
            rows[:, self.qfrc_slice] = qfrc
        return rows

    def step(self, ids: np.ndarray | None, keep: np.ndarray, start_rows: np.ndarray | None,
             new_x: np.ndarray, new_sensor: np.ndarray) -> None:
        """Evaluate the fields of the episodes ``ids`` (None: all) after a control
        step; the others and those in ``keep`` ([n] bool: diverged) keep theirs.

        ``start_rows`` (``"last_substep"``): mjSTATE_INTEGRATION rows ``[k, nint]`` at
        the start of the last substep of episodes ``ids``. ``new_x`` and
        ``new_sensor``: the FULLPHYSICS states and sensors after the step, ``[n, ...]``.
        """
        nxt = self._bufs[1] if self.current is self._bufs[0] else self._bufs[0]
        sel = np.arange(self.n) if ids is None else np.asarray(ids)
        failed = np.zeros(self.n, dtype=bool)
        if len(sel):
            if self.stage == "last_substep":
                failed[sel] = self._last_substep(sel, start_rows, nxt)
            else:
                failed[sel] = self._new_state(sel, new_x[sel], new_sensor[sel], nxt)
        old = keep | failed
        if ids is not None:
            old = old.copy()
            held = np.ones(self.n, dtype=bool)
            held[sel] = False
            old |= held
        if old.any():
            for name in self.names:
                nxt[name][old] = self.current[name][old]
        self.current = nxt

    def _model_of(self, i: int) -> mujoco.MjModel:
        return self.model if self.models is None else self.models[i]

    def _last_substep(self, sel, rows, out) -> np.ndarray:
        if self.per_episode:
            return self._per_episode(sel, rows, out, INTEGRATION)
        b = self._native_batch()
        b.state[sel] = rows
        return self._batch_call(lambda ids: b.step(ids=ids, nstep=1), sel, out)

    def _new_state(self, sel, x_full, sensor, out) -> np.ndarray:
        if self.per_episode:
            failed = self._per_episode(sel, x_full, out, FULLPHYSICS)
        else:
            b = self._native_batch()
            for full, integ in self._full_to_integration:
                b.state[sel, integ] = x_full[:, full]
            failed = self._batch_call(
                lambda ids: b.forward(ids=ids, stage=mujoco.mjtStage.mjSTAGE_VEL), sel, out)
        if len(self._acc_sensors):  # as dm_control: from the last substep's forward pass
            rows = out["sensordata"][sel]
            rows[:, self._acc_sensors] = sensor[:, self._acc_sensors]
            out["sensordata"][sel] = rows
        return failed

    # --- the batched computation -------------------------------------------------
    def _native_batch(self):
        from mujoco import batch

        if self._batch is None:
            self._batch = batch.Batch(self.model, self.n, nthread=self.nthread)
            self._batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
            # bound before the first call: a field bound later is copied out from then on
            self._bound = {name: self._batch.bind(name) for name in self.names}
        if self._batch_models is not self.models:
            self._batch.set_models(self.models)
            self._batch_models = self.models
        return self._batch

    def _batch_call(self, call, sel, out) -> np.ndarray:
        """Run ``call(ids)`` on the Batch; copy the fields of ``sel`` into ``out``;
        returns which of ``sel`` MuJoCo failed on (they keep their fields)."""
        from mujoco import batch

        ids = None if len(sel) == self.n else sel
        failed = np.zeros(len(sel), dtype=bool)
        try:
            call(ids)
        except batch.SimulationError as exc:
            failed = np.isin(sel, exc.ids)
        for name in self.names:
            out[name][sel] = self._bound[name][sel]
        return failed

    # --- per episode (lazily evaluated fields) -----------------------------------
    def _per_episode(self, sel, rows, out, spec) -> np.ndarray:
        """Replay (INTEGRATION rows: one mj_step) or recompute (FULLPHYSICS rows:
        mj_step1) each episode on one MjData per thread, then the lazy fields."""
        threads = min(self.nthread, len(sel))
        if self._datas is None:
            self._datas = [mujoco.MjData(self.model) for _ in range(self.nthread)]
        failed = np.zeros(len(sel), dtype=bool)
        after_step = spec == INTEGRATION
        names = self.names

        def work(t: int, lo: int, hi: int) -> None:
            data = self._datas[t]
            for j in range(lo, hi):
                i = int(sel[j])
                m = self._model_of(i)
                try:
                    if after_step:
                        mujoco.mj_setState(m, data, rows[j], spec)
                        mujoco.mj_step(m, data)
                    else:
                        mujoco.mj_resetData(m, data)
                        mujoco.mj_setState(m, data, rows[j], spec)
                        mujoco.mj_step1(m, data)
                    compute_lazy(m, data, names, after_step)
                except Exception:  # MuJoCo's error: this episode keeps its fields
                    failed[j] = True
                    continue
                copy_fields(data, out, i)

        edges = np.linspace(0, len(sel), threads + 1).round().astype(int)
        if threads <= 1:
            work(0, 0, len(sel))
            return failed
        if self._executor is None:
            self._executor = ThreadPoolExecutor(self.nthread - 1,
                                                thread_name_prefix="mjrl-fields")
        futures = [self._executor.submit(work, t, edges[t], edges[t + 1])
                   for t in range(1, threads)]
        work(0, edges[0], edges[1])
        for f in futures:
            f.result()
        return failed

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
        self._batch = self._bound = None
