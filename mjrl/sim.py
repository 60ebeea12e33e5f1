"""`BatchSim`: N episodes of one task advanced together.

Each control step is one call into MuJoCo's native batched rollout
(``mujoco.rollout``), which advances all N episodes by ``frame_skip`` physics
steps in a persistent thread pool with the GIL released. The action is held
for the whole control step. Actions outside the actuator ``ctrlrange`` are
clipped by MuJoCo itself (``ctrllimited``), so the policy's sampled action is
what gets scored.

When the task's physical parameters are randomized per episode (task option
``randomize``), the reset `State` carries one model per episode and the
rollout uses ``mujoco.rollout``'s list-of-models form. The task hooks
``applied_control`` (actuator failure) and ``applied_force`` (process noise,
passed as ``mjSTATE_QFRC_APPLIED`` controls for every substep) are called
once per control step.

An episode whose state turns non-finite, or whose time stops advancing
(MuJoCo resets a diverged ``MjData``), is flagged ``diverged``; its state is
frozen at the last good value so it never poisons the rest of the batch.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
from mujoco import rollout

from mjrl.task import State, Task, sensor_slices

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL)
QFRC_SPEC = int(mujoco.mjtState.mjSTATE_QFRC_APPLIED)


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


class BatchSim:
    """N copies of one task's model, stepped together.

    Args:
        task: the task whose model is simulated.
        n: number of episodes N.
        nthread: simulator threads; default: the cores available.
        chunk_size: episodes per thread-pool work item; default: N / nthread.
    """

    def __init__(self, task: Task, n: int, nthread: int | None = None,
                 chunk_size: int | None = None):
        self.task = task
        self.model = task.model
        self.n = int(n)
        self.nthread = available_cores() if nthread is None else int(nthread)
        self.chunk_size = chunk_size or max(1, self.n // max(1, self.nthread))
        m = self.model
        self.nstate = mujoco.mj_stateSize(m, STATE_SPEC)
        self.layout = state_layout(m)
        self.sensor_slices = sensor_slices(m)
        self._models = [m] * self.n
        self._datas = [mujoco.MjData(m) for _ in range(max(1, self.nthread))]
        self._pool = rollout.Rollout(nthread=self.nthread)
        fs = task.frame_skip
        self._x = np.zeros((self.n, self.nstate))
        self._control = np.zeros((self.n, fs, m.nu))
        self._state_out = np.zeros((self.n, fs, self.nstate))
        self._sensor_out = np.zeros((self.n, fs, m.nsensordata))
        self._sensordata = np.zeros((self.n, m.nsensordata))
        self.diverged = np.zeros(self.n, dtype=bool)
        self.step_index = 0
        self._dt = float(m.opt.timestep)
        self._step_time = fs * self._dt

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self):
        self.close()

    def set_state(self, state: State) -> State:
        """Start every episode from ``state`` (e.g. from ``task.initial_batch``)."""
        m, lay = self.model, self.layout
        x = np.zeros((self.n, self.nstate))
        x[:, lay["time"]] = state.time[:, None]
        x[:, lay["qpos"]] = state.qpos
        x[:, lay["qvel"]] = state.qvel
        if m.na:
            x[:, lay["act"]] = state.act
        self._x = x
        self._sensordata = np.array(state.sensordata, dtype=np.float64)
        self._set_episode_models(state)
        self.diverged[:] = False
        self.step_index = state.step
        return self.state()

    def reset(self, rng: np.random.Generator) -> State:
        """Sample N initial states from the task and start from them."""
        return self.set_state(self.task.initial_batch(rng, self.n))

    def state(self) -> State:
        """The current batch state (views copied, safe to keep)."""
        lay, x = self.layout, self._x
        return State(
            qpos=x[:, lay["qpos"]].copy(),
            qvel=x[:, lay["qvel"]].copy(),
            act=x[:, lay["act"]].copy() if "act" in lay else np.zeros((self.n, 0)),
            sensordata=self._sensordata.copy(),
            time=x[:, lay["time"]].reshape(-1).copy(),
            step=self.step_index,
            sensor_slices=self.sensor_slices,
            models=self._episode_models,
        )

    def step(self, action: np.ndarray) -> State:
        """Hold ``action`` ([N, nu]) for one control step; return the new state."""
        control, control_spec = self._control_input(action)
        self._pool.rollout(
            self._models, self._datas, self._x, control, control_spec=control_spec,
            skip_checks=True, nstep=self.task.frame_skip,
            state=self._state_out, sensordata=self._sensor_out,
            chunk_size=self.chunk_size,
        )
        new_x = self._state_out[:, -1]
        t = self.layout["time"]
        # MuJoCo resets a diverged MjData (time back to 0) and steps on, so a
        # control step that advanced time by less than frame_skip substeps diverged.
        advanced = new_x[:, t][:, 0] - self._x[:, t][:, 0]
        bad = ~np.isfinite(new_x).all(axis=1) | (advanced < self._step_time - 0.5 * self._dt)
        newly = bad & ~self.diverged
        self.diverged |= newly
        ok = ~self.diverged
        self._x[ok] = new_x[ok]
        self._sensordata[ok] = self._sensor_out[ok, -1]
        self.step_index += 1
        return self.state()

    # --- task hooks (mjrl.task / mjrl.task_options) -----------------------------
    # Per-episode models (State.models, from the `randomize` option), the
    # control the actuators actually receive (Task.applied_control: actuator
    # failure) and generalized forces per physics substep (Task.applied_force:
    # process noise, passed to mujoco.rollout as mjSTATE_QFRC_APPLIED controls).
    _episode_models: list | None = None

    def _set_episode_models(self, state: State) -> None:
        models = state.models
        if models is not None and len(models) != self.n:
            raise ValueError(f"state has {len(models)} models for {self.n} episodes")
        self._episode_models = None if models is None else list(models)
        self._models = self._episode_models or [self.model] * self.n

    def _control_input(self, action: np.ndarray) -> tuple[np.ndarray, int]:
        u = np.asarray(self.task.applied_control(np.asarray(action, dtype=np.float64)),
                       dtype=np.float64)
        force = self.task.applied_force(self.n, self.task.frame_skip)
        if force is None:
            self._control[:] = u[:, None, :]
            return self._control, CONTROL_SPEC
        fs = self.task.frame_skip
        control = np.empty((self.n, fs, self.model.nu + self.model.nv))
        control[:, :, : self.model.nu] = u[:, None, :]
        control[:, :, self.model.nu:] = force
        return control, CONTROL_SPEC | QFRC_SPEC
