"""`BatchSim`: N episodes of one task advanced together.

Each control step is one native call that advances all N episodes by
``frame_skip`` physics steps on a persistent thread pool with the GIL
released. The action is held for the whole control step. Actions outside the
actuator ``ctrlrange`` are clipped by MuJoCo itself (``ctrllimited``), so the
policy's sampled action is what gets scored.

Two engines do the stepping (`mjrl.engines`): ``"rollout"`` (default,
``mujoco.rollout``; stateless, so the solver's warm start restarts at every
control step) and ``"batch"`` (``mujoco.batch``; each episode keeps its whole
integration state, bit-identical to ``mj_step`` on one ``MjData``).

Divergence: an episode whose state turns non-finite, whose action is
non-finite, that raised a MuJoCo warning (bad qacc/qpos/qvel/ctrl; read per
episode by the batch engine) or whose time did not advance by the control step
(MuJoCo resets a diverged ``MjData`` to time 0, and the rollout engine stops
stepping an episode that warned) is flagged in ``diverged``. Its state is
frozen at the last good value so it never poisons the rest of the batch.

Held episodes: ``step(action, hold=mask)`` does not simulate the masked episodes
(they keep their state, unflagged); `mjrl.rollout.sample` holds those that have
terminated or diverged, whose later steps are masked anyway.

Lanes (rollout engine): with more than one simulator thread the batch is split into ``lanes``
contiguous blocks of episodes, each a BatchSim of its own on its own thread pool
of the parent's thread count (so a lane whose core is taken by another process
still gets its physics done by the other threads, as one pool would).
`mjrl.rollout.sample` drives every lane from its own Python thread (the
simulator and torch release the GIL), so one lane's policy forward and
bookkeeping overlap the other lanes' physics and no thread waits at a
per-step barrier for the slowest episode. Each lane still does one batched
policy forward and one native call per control step for its episodes. Lanes
change nothing in the results: the episodes are the same bit for bit
(tests/test_sim.py). A task whose hooks keep state between calls (a task
attribute ``thread_safe = False``, e.g. the noise options of
`mjrl.task_options`) is sampled in one lane.

Per-episode models (domain randomization): ``BatchSim(task, n, models=[...])``
with N models compiled from the same MJCF (same sizes, different parameters).
When the task's physical parameters are randomized per episode (task option
``randomize``), the reset `State` carries one model per episode instead, which
takes precedence. The task hooks ``applied_control`` (actuator failure) and
``applied_force`` (process noise, ``qfrc_applied`` for every substep) are
called once per control step.

MjData fields for the task hooks (``Task.data_fields``, read with
``state.data(name)``) are computed by `mjrl.physics_data` after every control
step; a task that declares none pays nothing.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from mjrl.engines import ENGINES, STATE_SPEC
from mjrl.errors import ConfigError
from mjrl.model import State, sensor_slices
from mjrl.physics_data import DataFields
from mjrl.task import Task

# Lanes start at multiples of this many episodes: the policies act in matrix
# products of this many rows (mjrl.policies.ROW_BLOCK, `blocked_linear`), so a
# lane's actions match the unsplit batch's bit for bit (tests/test_sim.py); a BLAS
# product of another shape can round the same rows differently.
MIN_LANE = 32
# Default lanes hold at least this many episodes, a whole block of the policy's
# rows: with fewer, each lane's fixed Python cost per control step outweighs its
# physics, and one lane on the thread pool samples faster (docs/performance.md,
# "Measurements behind the code's constants").
DEFAULT_LANE_EPISODES = MIN_LANE
MAX_VALUE = 1e10  # mjMAXVAL: MuJoCo treats larger qpos/qvel as diverged


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def state_layout(model: mujoco.MjModel, spec: int = STATE_SPEC) -> dict[str, slice]:
    """Slices of each state component inside an ``mj_getState`` vector of ``spec``."""
    names = {
        "time": mujoco.mjtState.mjSTATE_TIME,
        "qpos": mujoco.mjtState.mjSTATE_QPOS,
        "qvel": mujoco.mjtState.mjSTATE_QVEL,
        "act": mujoco.mjtState.mjSTATE_ACT,
    }
    layout, offset = {}, 0
    bit = 1
    while bit <= int(spec):
        if int(spec) & bit:
            size = mujoco.mj_stateSize(model, bit)
            for name, flag in names.items():
                if int(flag) == bit:
                    layout[name] = slice(offset, offset + size)
            offset += size
        bit <<= 1
    return layout


def lane_edges(n: int, lanes: int) -> list[int]:
    """Episode boundaries of ``lanes`` near-equal blocks of ``n``, each starting at
    a multiple of `MIN_LANE` when every block can hold that many."""
    if n < MIN_LANE * lanes:
        return [round(i * n / lanes) for i in range(lanes + 1)]
    blocks = n // MIN_LANE  # whole blocks; the last lane takes the remainder
    return [MIN_LANE * round(i * blocks / lanes) for i in range(lanes)] + [n]


def default_chunk_size(n: int, nthread: int) -> int:
    """Episodes per thread-pool work item: about eight work items per thread.

    Handing out a chunk costs far less than stepping even one episode by a
    control step, while small chunks keep every thread busy when another is
    descheduled on shared cores (docs/performance.md).
    """
    return max(1, -(-int(n) // (8 * max(1, int(nthread)))))


def make_sim(task: Task, n: int, nthread: int | None = None):
    """The simulator that samples ``task``: a `BatchSim` of ``n`` episodes, or the
    task's own simulator when it brings one (a ``make_sim(n, nthread)`` method, as
    the gymnasium and dm_control adapters' `mjrl.adapters.EnvSim` do)."""
    own = getattr(task, "make_sim", None)
    if own is not None:
        return own(n, nthread=nthread)
    return BatchSim(task, n, nthread=nthread)


class BatchSim:
    """N copies of one task's model, stepped together.

    Args:
        task: the task whose model is simulated.
        n: number of episodes N.
        nthread: simulator threads; default: the cores available.
        chunk_size: episodes per thread-pool work item (rollout engine);
            default: `default_chunk_size`.
        models: N models for per-episode parameters (domain randomization),
            compiled from the task's MJCF so the sizes match; default: the
            task's model for every episode.
        engine: ``"rollout"`` or ``"batch"`` (see the module docstring).
        lanes: blocks of episodes sampled concurrently by `mjrl.rollout.sample`,
            each from its own Python thread; default (rollout engine): one per simulator
            thread, with at least `DEFAULT_LANE_EPISODES` episodes each; 1 for
            the batch engine and for a task with ``thread_safe = False``.
    """

    _engine = _executor = _lane_sims = _data_fields = None

    def __init__(self, task: Task, n: int, nthread: int | None = None,
                 chunk_size: int | None = None, models: list[mujoco.MjModel] | None = None,
                 engine: str = "rollout", lanes: int | None = None):
        if engine not in ENGINES:
            raise ConfigError(f"unknown sim engine {engine!r}; choose one of {', '.join(ENGINES)}")
        self.task = task
        self.model = task.model
        self.n = int(n)
        if self.n < 1:
            raise ConfigError(f"BatchSim needs at least one episode, got n={n}")
        self.nthread = max(1, available_cores() if nthread is None else int(nthread))
        self.chunk_size = int(chunk_size or default_chunk_size(self.n, self.nthread))
        self.engine = engine
        self.lanes = self._lane_count(lanes)
        m = self.model
        self._models = self._default_models = self._check_models(models)
        self._ctor_models = None if models is None else self._models
        self._episode_models = self._ctor_models
        self.nstate = mujoco.mj_stateSize(m, STATE_SPEC)
        self.layout = state_layout(m)
        self.sensor_slices = sensor_slices(m)
        fs = task.frame_skip
        # Two state buffers: a step writes the other one and swaps, so the views
        # handed out by step(copy=False) stay valid until the step after next.
        self._xs = [np.zeros((self.n, self.nstate)) for _ in range(2)]
        self._sensors = [np.zeros((self.n, m.nsensordata)) for _ in range(2)]
        self._x, self._sensordata = self._xs[0], self._sensors[0]
        self.diverged = np.zeros(self.n, dtype=bool)
        self.step_index = 0
        self._dt = float(m.opt.timestep)
        self._step_time = fs * self._dt
        self._time_index = self.layout["time"].start
        self._min_advance = self._step_time - 0.5 * self._dt
        if task.data_fields:  # MjData fields for the hooks (mjrl.physics_data)
            self._data_fields = DataFields(task, self.n, self.nthread)
        self._substep_rows = None  # integration states before the last substep (engines)
        self._engine = ENGINES[engine](self)

    def _check_models(self, models) -> list[mujoco.MjModel]:
        m = self.model
        if models is None:
            return [m] * self.n
        models = list(models)
        if len(models) != self.n:
            raise ConfigError(f"BatchSim got {len(models)} models for n={self.n} episodes; "
                              "pass one model per episode")
        for i, mi in enumerate(models):
            if not isinstance(mi, mujoco.MjModel) or (mi.nq, mi.nv, mi.nu, mi.na, mi.nsensordata) \
                    != (m.nq, m.nv, m.nu, m.na, m.nsensordata):
                raise ConfigError(f"model {i} does not match the task's model sizes; compile "
                                  "each per-episode model from the task's MJCF")
        return models

    def _lane_count(self, lanes: int | None) -> int:
        thread_safe = bool(getattr(self.task, "thread_safe", True))
        if lanes is None:  # lanes of at least DEFAULT_LANE_EPISODES episodes
            if not thread_safe or self.engine == "batch":
                return 1  # the batch engine's own threads beat lanes (performance.md)
            return max(1, min(self.nthread, self.n // DEFAULT_LANE_EPISODES))
        lanes = int(lanes)
        if not 1 <= lanes <= self.n:
            raise ConfigError(f"BatchSim lanes={lanes} is invalid: use 1 to n={self.n} lanes")
        if lanes > 1 and not thread_safe:
            raise ConfigError(f"task {self.task.name!r} keeps state in its hooks "
                              "(thread_safe = False): sample it with lanes=1")
        return lanes

    def lane_sims(self) -> list[tuple[int, int, BatchSim]]:
        """The lanes as (first episode, end, BatchSim of those episodes on a thread pool
        of this BatchSim's thread count)."""
        if self._lane_sims is None:
            edges = lane_edges(self.n, self.lanes)
            models = self._ctor_models
            self._lane_sims = [
                (lo, hi, BatchSim(self.task, hi - lo, nthread=self.nthread, engine=self.engine,
                                  lanes=1, models=None if models is None else models[lo:hi]))
                for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
        return self._lane_sims

    def lane_executor(self) -> ThreadPoolExecutor:
        """Threads for lanes 1.. (lane 0 runs on the calling thread)."""
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max(1, self.lanes - 1),
                                                thread_name_prefix="mjrl-lane")
        return self._executor

    def gather_lanes(self) -> None:
        """Take the lanes' current states as this batch's (after a lane-wise rollout).

        A lane whose episodes all ended stops early (`mjrl.rollout`), so lanes may
        stand at different steps; the batch's step index is the furthest one."""
        self.step_index = 0
        for lo, hi, lane in self._lane_sims or ():
            self._x[lo:hi] = lane._x
            self._sensordata[lo:hi] = lane._sensordata
            self.diverged[lo:hi] = lane.diverged
            if self._data_fields is not None:
                self._data_fields.assign(lo, hi, lane._data_fields.current)
            self.step_index = max(self.step_index, lane.step_index)
        self._engine.load(~self.diverged)  # continue from here (the warm start restarts)

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
        for _, _, lane in self._lane_sims or ():
            lane.close()
        self._lane_sims = None
        if self._engine is not None:
            self._engine.close()
            self._engine = None
        if self._data_fields is not None:
            self._data_fields.close()

    def __del__(self):
        self.close()

    def set_state(self, state: State) -> State:
        """Start every episode from ``state`` (e.g. from ``task.initial_batch``)."""
        m, lay = self.model, self.layout
        x = np.zeros((self.n, self.nstate))
        x[:, lay["time"]] = np.asarray(state.time).reshape(self.n, 1)
        x[:, lay["qpos"]] = state.qpos
        x[:, lay["qvel"]] = state.qvel
        if m.na:
            x[:, lay["act"]] = state.act
        self._x[:] = x
        self._sensordata[:] = np.asarray(state.sensordata, dtype=np.float64)
        self._set_episode_models(state)
        if self._data_fields is not None:
            self._data_fields.set_models(self._episode_models)
            self._data_fields.set_state(state)
        # MuJoCo would reset a non-finite or huge initial state and step on.
        self.diverged[:] = ~(np.isfinite(x).all(1) & (np.abs(x) < MAX_VALUE).all(1))
        self.step_index = state.step
        self._engine.start(~self.diverged)
        return self.state()

    def start_episodes(self, ids: np.ndarray, state: State) -> State:
        """Start new episodes in rows ``ids`` from ``state`` (``[len(ids)]``, e.g. from
        ``task.initial_batch``), the other rows untouched; returns the current state
        as views (see `state`). A new episode's row is not diverged, and with the
        ``randomize`` task option it takes the episode's own model. The sampler
        with every slot busy (`mjrl.slots`) restarts ended episodes this way."""
        ids = np.asarray(ids, dtype=np.intp)
        m, lay = self.model, self.layout
        x = np.zeros((len(ids), self.nstate))
        x[:, lay["time"]] = np.asarray(state.time).reshape(len(ids), 1)
        x[:, lay["qpos"]] = state.qpos
        x[:, lay["qvel"]] = state.qvel
        if m.na:
            x[:, lay["act"]] = state.act
        self._x[ids] = x
        self._sensordata[ids] = np.asarray(state.sensordata, dtype=np.float64)
        models = getattr(state, "models", None)
        if models is not None:
            if len(models) != len(ids):
                raise ValueError(f"state has {len(models)} models for {len(ids)} episodes")
            episode_models = list(self._episode_models or self._default_models)
            for i, model in zip(ids, models, strict=True):
                episode_models[i] = model
            self._episode_models = self._models = episode_models
        if self._data_fields is not None:
            self._data_fields.set_models(self._episode_models)
            self._data_fields.set_rows(ids, state)
        self.diverged[ids] = ~(np.isfinite(x).all(1) & (np.abs(x) < MAX_VALUE).all(1))
        self._engine.restart(ids, ~self.diverged[ids])
        return self.state(copy=False)

    @property
    def _time(self) -> np.ndarray:
        return self._x[:, self._time_index]

    def reset(self, rng: np.random.Generator) -> State:
        """Sample N initial states from the task and start from them."""
        return self.set_state(self.task.initial_batch(rng, self.n))

    def state(self, copy: bool = True) -> State:
        """The current batch state: copies, safe to keep; or with ``copy=False``
        views, valid until the step after next (what the sampler needs)."""
        lay, x = self.layout, self._x
        if copy:
            return State(
                qpos=x[:, lay["qpos"]].copy(),
                qvel=x[:, lay["qvel"]].copy(),
                act=x[:, lay["act"]].copy() if "act" in lay else np.zeros((self.n, 0)),
                sensordata=self._sensordata.copy(),
                time=self._time.copy(),
                step=self.step_index,
                sensor_slices=self.sensor_slices,
                models=self._episode_models,
                fields=self._fields(copy),
            )
        return State(
            qpos=x[:, lay["qpos"]], qvel=x[:, lay["qvel"]],
            act=x[:, lay["act"]] if "act" in lay else x[:, :0],
            sensordata=self._sensordata, time=self._time, step=self.step_index,
            sensor_slices=self.sensor_slices, models=self._episode_models,
            fields=self._fields(copy),
        )

    def _fields(self, copy: bool) -> dict:
        return {} if self._data_fields is None else self._data_fields.view(copy)

    def step(self, action: np.ndarray, copy: bool = True,
             hold: np.ndarray | None = None) -> State:
        """Hold ``action`` ([N, nu]) for one control step; return the new state
        (``copy=False``: as views, see `state`).

        ``hold`` ([N] bool, optional): episodes not to simulate, such as those that
        have ended. They keep their state, as a diverged episode does, and are not
        flagged; the others step exactly as they would in the whole batch.
        """
        action = np.asarray(action, dtype=np.float64)
        bad = None
        if not np.isfinite(action).all():
            bad = ~np.isfinite(action).all(axis=1)
            action = np.where(bad[:, None], 0.0, action)
        ids = None
        if hold is not None:
            hold = np.asarray(hold, dtype=bool).reshape(self.n)
            ids = np.flatnonzero(~hold) if hold.any() else None
            if bad is not None:
                bad &= ~hold
        new_x, new_sensor, warned = self._engine.advance(action, ids)
        # MuJoCo resets a diverged MjData (time back to 0) and steps on, and the
        # rollout engine stops stepping an episode that warned: either way the
        # control step advanced time by less than frame_skip substeps.
        slow = new_x[:, self._time_index] < self._time + self._min_advance
        if warned is not None:
            slow |= warned
        if ids is not None:
            slow &= ~hold
        if bad is not None or slow.any() or not np.isfinite(new_x).all():
            bad = slow | ~np.isfinite(new_x).all(axis=1) | (False if bad is None else bad)
            self.diverged |= bad
        k = 1 if self._x is self._xs[0] else 0
        x, sensor = self._xs[k], self._sensors[k]
        x[:] = new_x
        sensor[:] = new_sensor
        if self.diverged.any():  # frozen at the last good state
            x[self.diverged] = self._x[self.diverged]
            sensor[self.diverged] = self._sensordata[self.diverged]
        self._x, self._sensordata = x, sensor
        if self._data_fields is not None:
            self._data_fields.step(ids, self.diverged, self._substep_rows, new_x, new_sensor)
        self.step_index += 1
        return self.state(copy)

    def _set_episode_models(self, state: State) -> None:
        models = getattr(state, "models", None)
        if models is not None and len(models) != self.n:
            raise ValueError(f"state has {len(models)} models for {self.n} episodes")
        self._episode_models = self._ctor_models if models is None else list(models)
        self._models = self._default_models if models is None else self._episode_models
