"""The training loop: iterate, log, checkpoint, handle signals, resume.

``train(config)`` is the Python API used by the ``mjrl train`` command::

    import mjrl
    result = mjrl.train(mjrl.TrainConfig(task="pendulum-swingup", iterations=50))
    print(result.metrics[-1]["cost_mean"])

``resume(run_dir)`` continues a run from its checkpoint (``mjrl train
--resume``); with the same thread count the result is bit for bit the one an
uninterrupted run gives.

The loop itself is `Trainer.run`. Other parts hook into it with `Callback`
objects: ``on_iteration`` after each iteration is logged, ``on_checkpoint``
after each checkpoint, ``on_exit`` exactly once however the run ends (a
recorder flushes and closes its ``.rrd`` there).

What the loop guarantees (docs/reliability.md has the full table):

* SIGINT or SIGTERM lets the current iteration finish, writes a checkpoint and
  raises `TrainingInterrupted` (a ``KeyboardInterrupt``) saying how to resume;
  a second signal abandons the iteration, leaving the last checkpoint intact.
* An update whose loss or gradient is non-finite is skipped and its batch
  discarded; ``max_skipped_updates`` such updates in a row stop the run with a
  `TrainingError`, without overwriting the last good checkpoint.
* A file that cannot be written (a full disk, a read-only directory) raises a
  `RunDirError` naming it; the previous checkpoint stays intact.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path

import torch

from mjrl import checkpoint
from mjrl.config import TrainConfig
from mjrl.errors import (
    CheckpointError,
    ConfigError,
    RunDirError,
    TrainingError,
    TrainingInterrupted,
)
from mjrl.learner import Learner, build, config_of, evaluate, iteration_step, snapshot
from mjrl.rollout import torch_threads
from mjrl.rundir import (
    MUJOCO_LOG,
    MetricsLog,
    RunLock,
    check_writable,
    default_run_dir,
    mujoco_log,
    prepare_run_dir,
    read_run_config,
    write_config,
    writing,
)
from mjrl.samplers import make_sampler
from mjrl.sim import available_cores


@dataclass
class TrainResult:
    run_dir: Path
    config: TrainConfig
    metrics: list[dict] = field(default_factory=list)
    eval_cost_mean: float = math.nan
    eval_cost_std: float = math.nan
    eval_diverged: int = 0
    learner: Learner | None = None


class Callback:
    """Hooks into `Trainer.run`. Override the ones you need; all are no-ops here."""

    def on_iteration(self, trainer: Trainer, metrics: dict) -> None:
        """After an iteration's metrics are logged (and before its checkpoint)."""

    def on_checkpoint(self, trainer: Trainer, path: Path) -> None:
        """After ``checkpoint.pt`` is written."""

    def on_exit(self, trainer: Trainer, reason: str) -> None:
        """Once, however the run ends: ``"finished"``, ``"interrupted"`` or ``"failed"``.

        Release resources here (flush and close files), so that an
        interrupted run leaves every file it wrote valid.
        """


class RecorderCallback(Callback):
    """Keeps the run's ``episodes.rrd`` complete: curves every iteration, the
    policy every ``record_every`` iterations, the final policy always, and a
    flush on any exit (so an interrupted run leaves a valid file).

    A recording due during the run (its evaluation episodes and the rewrite of
    the file) runs on a thread of its own beside training, from a copy of the
    policy and normalizer (`mjrl.learner.snapshot`), so it takes nothing from
    the iteration's wall-clock; its episodes draw from their own generators,
    so nothing in the run changes. The recorder's work stays in order (one
    thread), an error in it is raised at the next iteration, and the final
    recording waits for it. A task whose hooks keep state (``thread_safe =
    False``) records in line.

    The recording is rewritten from memory; a resumed run starts it again from
    the run's metrics (episodes recorded before the interruption are not kept).
    """

    def __init__(self, run_dir: Path, learner: Learner, history: Sequence[dict] = ()):
        from mjrl.viz.recorder import RunRecorder

        cfg = learner.config
        self.path = Path(run_dir) / "episodes.rrd"
        self.recorder = RunRecorder(self.path, learner, every=cfg.record_every,
                                    episodes=cfg.record_episodes,
                                    threads=cfg.threads or available_cores())
        if self.recorder.enabled:
            self.recorder.recording.metrics.extend(dict(m) for m in history)
        self.beside = bool(getattr(learner.task, "thread_safe", True))
        self._worker: ThreadPoolExecutor | None = None
        self._pending: Future | None = None

    def _written(self, fn, *args) -> None:
        with writing(self.path):
            fn(*args)

    def _join(self) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def on_iteration(self, trainer: Trainer, metrics: dict) -> None:
        self._join()
        if not (self.beside and self.recorder.due(metrics)):
            self._written(self.recorder.on_iteration, metrics)
            return
        if self._worker is None:
            self._worker = ThreadPoolExecutor(1, thread_name_prefix="mjrl-record",
                                              initializer=torch.set_num_threads,
                                              initargs=(1,))
        self._pending = self._worker.submit(self._written, self.recorder.on_iteration,
                                            dict(metrics), snapshot(trainer.learner))

    def on_exit(self, trainer: Trainer, reason: str) -> None:
        try:
            self._join()  # an error of a recording beside training surfaces here
        finally:
            if self._worker is not None:
                self._worker.shutdown(wait=True)
                self._worker = None
            with writing(self.path):
                if reason == "finished":
                    self.recorder.record_policy(trainer.learner)  # the final policy, always
                self.recorder.close()


# --- the loop -----------------------------------------------------------------------

class Trainer:
    """Runs a `Learner` to ``config.iterations`` in ``run_dir``.

    Each iteration, top to bottom: `iteration_step`; bookkeeping; a line in
    ``metrics.jsonl``; the progress bar; ``on_iteration`` callbacks; the
    skipped-update check; every ``checkpoint_every`` iterations a checkpoint.
    At the end: a checkpoint, the evaluation and the recording.

    Args:
        learner: a built (and, when resuming, loaded) learner.
        run_dir: an existing, writable run directory.
        progress: show a progress bar.
        callbacks: `Callback` objects.
        history: metrics of the iterations already done (when resuming).
        counters: the checkpoint's ``"progress"`` entry (when resuming).
    """

    def __init__(self, learner: Learner, run_dir: Path, *, progress: bool = True,
                 callbacks: Sequence[Callback] = (), history: Sequence[dict] = (),
                 counters: dict | None = None):
        counters = counters or {}
        self.learner, self.config = learner, learner.config
        self.run_dir = Path(run_dir)
        self.checkpoint_path = self.run_dir / checkpoint.NAME
        self.callbacks = list(callbacks)
        self.metrics: list[dict] = list(history)
        self.log = MetricsLog(self.run_dir / "metrics.jsonl")
        self.progress = progress
        self.env_steps = int(counters.get("env_steps", 0))
        self.wall_offset = float(counters.get("wall_seconds", 0.0))
        self.consecutive_skips = int(counters.get("consecutive_skips", 0))
        # The iteration the checkpoint on disk holds; None until one is written.
        self.checkpoint_iteration: int | None = learner.iteration if counters else None
        self.stop_signal: int | None = None
        self.finishing = False  # the iterations are done and checkpointed
        self._t_start = time.perf_counter()

    # The signal handler: the first signal asks the loop to stop after the
    # current iteration; a second one abandons it at once.
    def _on_signal(self, signum, frame) -> None:
        if self.stop_signal is None:
            self.stop_signal = signum
            name = signal.Signals(signum).name
            if self.finishing:
                sys.stderr.write(f"\nmjrl: {name} received: checkpoint {self.checkpoint_path} "
                                 f"is written (iteration {self.checkpoint_iteration}); "
                                 "finishing the final evaluation and recording (send it "
                                 "again to stop at once)\n")
            else:
                sys.stderr.write(f"\nmjrl: {name} received: finishing the current iteration, "
                                 "then writing a checkpoint (send it again to stop at once)\n")
            sys.stderr.flush()
            return
        raise TrainingInterrupted(signum, self.run_dir, self.checkpoint_iteration,
                                  abandoned=True)

    @contextmanager
    def _signals(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield  # handlers can only be set from the main thread
            return
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)

    def run(self) -> TrainResult:
        cfg, learner = self.config, self.learner
        threads = cfg.threads or available_cores()
        reason = "failed"
        self._t_start = time.perf_counter()
        # torch threads of the updates (sampling runs torch on one thread meanwhile, so
        # the simulator's threads own the cores); one rounds alike for any core count
        with self._signals(), mujoco_log(self.run_dir / MUJOCO_LOG), \
                torch_threads(cfg.update_threads or available_cores()):
            sampler = make_sampler(cfg, learner.task, learner.policy, learner.normalizer,
                                   threads)
            learner.fit_beside_sampling = True  # joined before predictions and checkpoints
            if cfg.max_env_steps:  # a step budget: the bar counts env steps
                bar = _progress(cfg.max_env_steps, self.progress, initial=self.env_steps,
                                unit="step")
            else:
                bar = _progress(cfg.iterations, self.progress, initial=learner.iteration)
            pending = None  # the exception ending the run, if one does
            try:
                self.log.open()
                while learner.iteration < cfg.iterations and self.stop_signal is None \
                        and not (cfg.max_env_steps and self.env_steps >= cfg.max_env_steps):
                    self._iterate(sampler, bar)
                self.save_checkpoint()
                if self.stop_signal is not None:
                    reason = "interrupted"
                    raise TrainingInterrupted(self.stop_signal, self.run_dir, learner.iteration)
                self.finishing = True
                bar.close()
                sampler.close()
                result = self._finish(threads)
                reason = "finished"
            except BaseException as exc:
                pending = exc
                if isinstance(exc, KeyboardInterrupt):
                    reason = "interrupted"
                raise
            finally:
                bar.close()
                sampler.close()
                learner.close()
                learner.fit_beside_sampling = False
                self.log.close()
                self._exit_callbacks(reason, pending)
        if self.stop_signal is not None:  # a signal during the final evaluation or recording
            raise TrainingInterrupted(self.stop_signal, self.run_dir, learner.iteration)
        return result

    def _exit_callbacks(self, reason: str, pending: BaseException | None) -> None:
        """Every callback's ``on_exit``. While an exception already ends the run, a
        callback's own failure (say, the recording on the same full disk) is dropped,
        so the user sees the first fault; otherwise the first failure is raised after
        every callback has run."""
        error = None
        for cb in self.callbacks:
            try:
                cb.on_exit(self, reason)
            except BaseException as exc:
                if pending is None and error is None:
                    error = exc
        if error is not None:
            raise error

    def _iterate(self, sampler, bar) -> None:
        cfg, learner = self.config, self.learner
        m = iteration_step(learner, sampler, self.env_steps)
        self.env_steps += m["env_steps_iter"]
        m["env_steps"] = self.env_steps
        m["wall_seconds"] = self.wall_offset + time.perf_counter() - self._t_start
        self.consecutive_skips = self.consecutive_skips + 1 if m["skipped_update"] else 0
        self.metrics.append(m)
        self.log.append(m)
        bar.set_postfix_str(_postfix(self.metrics), refresh=False)
        bar.update(min(m["env_steps_iter"], max(0, cfg.max_env_steps - bar.n))
                   if cfg.max_env_steps else 1)
        for cb in self.callbacks:
            cb.on_iteration(self, m)
        if m["skipped_update"]:
            reason = m.get("skip_reason", "gradient")
            bar.write(f"mjrl: iteration {learner.iteration}: {_skip_text(reason, m)}; update "
                      f"skipped ({self.consecutive_skips} in a row, limit "
                      f"{cfg.max_skipped_updates})", file=sys.stderr)
            if self.consecutive_skips >= cfg.max_skipped_updates:
                raise TrainingError(f"{_stop_text(reason, self.consecutive_skips)}; stopping: "
                                    f"{self._kept()}. {SKIP_ADVICE[reason]}")
        elif learner.iteration % cfg.checkpoint_every == 0:
            self.save_checkpoint()

    def _kept(self) -> str:
        return ("no checkpoint was written yet" if self.checkpoint_iteration is None
                else f"the last good checkpoint is {self.checkpoint_path} "
                f"(iteration {self.checkpoint_iteration})")

    def save_checkpoint(self) -> None:
        """Write everything needed to continue the run, atomically.

        ``metrics.jsonl`` is flushed to disk first, so a checkpoint never counts
        lines that a power cut could take back. A learner whose parameters or
        statistics are not finite is never written: the last good checkpoint stays.
        """
        bad = _nonfinite(self.learner)
        if bad:
            raise TrainingError(
                f"iteration {self.learner.iteration}: the {bad} became non-finite; stopping "
                f"without checkpointing it: {self._kept()}. Try a lower --lr, --baseline-lr "
                "or a --max-grad-norm, in a new run")
        self.log.sync()
        payload = self.learner.state_dict()
        payload["progress"] = {
            "env_steps": self.env_steps,
            "wall_seconds": self.wall_offset + time.perf_counter() - self._t_start,
            "consecutive_skips": self.consecutive_skips,
            "metrics_lines": len(self.metrics),
        }
        checkpoint.save(self.checkpoint_path, payload)
        self.checkpoint_iteration = self.learner.iteration
        for cb in self.callbacks:
            cb.on_checkpoint(self, self.checkpoint_path)

    def _finish(self, threads: int) -> TrainResult:
        cfg, learner = self.config, self.learner
        result = TrainResult(self.run_dir, cfg, metrics=self.metrics, learner=learner)
        ev = evaluate(learner, cfg.eval_episodes, threads=threads)
        result.eval_cost_mean = float(ev.episode_cost.mean())
        result.eval_cost_std = float(ev.episode_cost.std(unbiased=False))
        result.eval_diverged = int(ev.diverged.sum())
        return result


def _skip_text(reason: str, m: dict) -> str:
    if reason == "no_env_step":
        return "no finite env step (every episode diverged at its first step)"
    if reason == "parameters":
        return (f"the update made the parameters non-finite (loss {m['loss']}, gradient norm "
                f"{m['grad_norm']}); they are restored")
    return f"non-finite loss ({m['loss']}) or gradient norm ({m['grad_norm']})"


def _stop_text(reason: str, k: int) -> str:
    if reason == "no_env_step":
        return (f"{k} consecutive iterations had no finite env step (every episode diverged "
                "at its first step)")
    if reason == "parameters":
        return f"{k} consecutive updates made the parameters non-finite"
    return f"{k} consecutive updates had a non-finite loss or gradient"


SKIP_ADVICE = {
    "gradient": "Try a lower --lr or a --max-grad-norm, in a new run",
    "parameters": "Try a lower --lr or a --max-grad-norm, in a new run",
    "no_env_step": "The physics diverges at once: check the task's --task-option values "
                   "and its model (actuator gears, masses, time step), in a new run",
}


def _nonfinite(learner: Learner) -> str:
    """Which of the learner's parameters and statistics hold a non-finite value ('' if none)."""
    parts = {"policy parameters": learner.policy.state_dict(),
             "baseline parameters": learner.baseline.state_dict(),
             "observation statistics": learner.normalizer.state_dict()}
    return ", ".join(name for name, sd in parts.items()
                     if any(isinstance(v, torch.Tensor) and v.is_floating_point()
                            and not bool(torch.isfinite(v).all()) for v in sd.values()))


def train(config: TrainConfig, run_dir: str | Path | None = None, *, overwrite: bool = False,
          progress: bool = True, callbacks: Sequence[Callback] = ()) -> TrainResult:
    """Train a Gaussian policy by the policy gradient ``config`` chooses (the built-in
    defaults: REINFORCE, cost-to-go minus a learned MLP baseline, Adam; a task's tuned
    defaults may use GAE or the natural gradient: `mjrl.config.describe_algorithm`).

    Writes ``config.toml``, ``metrics.jsonl``, ``checkpoint.pt`` and
    ``episodes.rrd`` into ``run_dir`` (default ``runs/<task>-<timestamp>``).
    Raises `TrainingInterrupted` on SIGINT/SIGTERM (after a checkpoint).
    """
    learner = build(config)
    run_dir = Path(run_dir or default_run_dir(config.task))
    with prepare_run_dir(run_dir, overwrite):  # locked until the run ends
        write_config(run_dir, config)
        callbacks = [*callbacks, RecorderCallback(run_dir, learner)]
        return Trainer(learner, run_dir, progress=progress, callbacks=callbacks).run()


# Options that may change when a run is resumed: they do not alter what is learned.
RESUMABLE = ("iterations", "threads", "checkpoint_every", "eval_episodes", "record_episodes",
             "record_every",
             "max_skipped_updates",
             "backend", "address", "workers")  # seeds are per episode: any backend, same run


def resume(run_dir: str | Path, overrides: dict | None = None, *, progress: bool = True,
           callbacks: Sequence[Callback] = ()) -> TrainResult:
    """Continue the run in ``run_dir`` from its checkpoint, with its saved config.

    ``overrides`` may change the options in `RESUMABLE` (e.g. raise
    ``iterations``); anything else would change the run, so it is refused, as
    is a checkpoint whose config differs from the run's ``config.toml``.
    ``metrics.jsonl`` is cut back to the checkpoint's iteration first. The run
    directory is locked before anything is read (`mjrl.rundir.RunLock`).
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunDirError(f"cannot resume {run_dir}: no such run directory; give the directory "
                          "a run was started in (`mjrl train --out DIR`)")
    path = run_dir / checkpoint.NAME
    if not path.exists():
        raise CheckpointError(
            f"cannot resume {run_dir}: it has no {checkpoint.NAME} (the run stopped before its "
            f"first checkpoint); start it again with `mjrl train --out {run_dir} --overwrite`"
        )
    with RunLock(run_dir):  # until the run ends: a process still writing it would move on
        return _resume(run_dir, path, overrides or {}, progress, callbacks)


def _resume(run_dir: Path, path: Path, overrides: dict, progress: bool,
            callbacks: Sequence[Callback]) -> TrainResult:
    payload = checkpoint.load(path)
    saved = config_of(payload, origin=str(path))
    _check_run_config(run_dir, saved, payload)
    cfg = saved.with_overrides(overrides, origin="resume")
    changed = [k for k in overrides if k not in RESUMABLE
               and getattr(cfg, k) != getattr(saved, k)]
    if changed:
        raise ConfigError(
            f"cannot change {', '.join(changed)} when resuming {run_dir}: the run continues "
            "with its saved config; start a new run (another --out) to change it. On resume "
            "you may change: " + ", ".join("--" + k.replace("_", "-") for k in RESUMABLE)
        )
    cfg.validate()
    if cfg.lr_schedule != "constant" and cfg.iterations != saved.iterations:
        raise ConfigError(
            f"cannot change iterations ({saved.iterations} -> {cfg.iterations}) when resuming "
            f"{run_dir}: its lr_schedule {cfg.lr_schedule!r} spreads the step sizes over "
            f"{saved.iterations} iterations; resume without --iterations, or start a new run")
    done = int(payload.get("iteration", 0))
    if cfg.iterations < done:
        raise ConfigError(f"iterations = {cfg.iterations} is fewer than the {done} iterations "
                          f"{run_dir} has done; pass --iterations {done} or more")
    learner = build(cfg)
    learner.load_state_dict(payload)
    check_writable(run_dir)
    log = MetricsLog(run_dir / "metrics.jsonl")
    history = log.truncate(learner.iteration)
    counters = payload.get("progress") or {"env_steps": sum(m["env_steps_iter"] for m in history)}
    _warn_missing_metrics(log, history, int(counters.get("metrics_lines", learner.iteration)),
                          learner.iteration)
    write_config(run_dir, cfg)
    callbacks = [*callbacks, RecorderCallback(run_dir, learner, history)]
    return Trainer(learner, run_dir, progress=progress, callbacks=callbacks, history=history,
                   counters=counters).run()


def _check_run_config(run_dir: Path, saved: TrainConfig, payload: dict) -> None:
    """Refuse a checkpoint that is not the run's: its task, or an option that a
    resume may not change, differs from the run's ``config.toml`` (a checkpoint
    copied from another run, or a config.toml edited by hand)."""
    where = run_dir / checkpoint.NAME
    task = payload.get("task")
    if task is not None and task != saved.task:
        raise CheckpointError(
            f"{where} holds a policy of task {task!r} but a config of task {saved.task!r}; it "
            "is damaged or pieced together: resume from an intact copy, or start a new run")
    path = run_dir / "config.toml"
    if not path.exists():
        return  # nothing to compare; the resume writes it
    fix = (f"a resume continues the checkpoint's run: restore config.toml (or delete it to "
           f"take the checkpoint's config), or start a new run with --config {path}")
    try:
        on_disk = read_run_config(path)
    except ConfigError as exc:
        raise ConfigError(f"cannot resume {run_dir}: {exc}; {fix}") from None
    differ = [f.name for f in fields(TrainConfig) if f.name not in RESUMABLE
              and getattr(on_disk, f.name) != getattr(saved, f.name)]
    if differ:
        shown = "; ".join(f"{k} = {getattr(on_disk, k)!r} in config.toml, "
                          f"{getattr(saved, k)!r} in {checkpoint.NAME}" for k in differ[:3])
        more = f" and {len(differ) - 3} more" if len(differ) > 3 else ""
        raise ConfigError(
            f"{path} does not match {where} ({shown}{more}): config.toml was edited, or the "
            f"checkpoint comes from another run; {fix}")


def _warn_missing_metrics(log: MetricsLog, history: list[dict], expected: int,
                          iteration: int) -> None:
    """Say so when ``metrics.jsonl`` holds fewer intact lines than the checkpoint counted:
    the run goes on (the checkpoint is what it continues from), without those lines."""
    if len(history) >= expected:
        return
    have = {int(r["iteration"]) for r in history}
    missing = [i for i in range(1, iteration + 1) if i not in have]
    listed = ", ".join(map(str, missing[:5])) + (f", ... ({len(missing)} in all)"
                                                 if len(missing) > 5 else "")
    unreadable = (f"; {log.unreadable} unreadable line{'s' * (log.unreadable != 1)} dropped"
                  if log.unreadable else "")
    sys.stderr.write(
        f"mjrl: warning: {log.path} holds {len(history)} intact lines of the {expected} its "
        f"checkpoint counted (missing: iteration{'s' * (len(missing) != 1)} {listed}"
        f"{unreadable}); the run continues without them\n")
    sys.stderr.flush()


def _progress(total: int, enabled: bool, initial: int = 0, unit: str = "it"):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=min(initial, total), desc="train", unit=unit,
                disable=not enabled, dynamic_ncols=True, unit_scale=unit == "step")


def _postfix(metrics: list[dict]) -> str:
    m = metrics[-1]
    text = f"steps {m['env_steps']:,} cost {m['cost_mean']:.2f}"
    if len(metrics) > 1:
        k = min(10, len(metrics) - 1)
        delta = m["cost_mean"] - metrics[-1 - k]["cost_mean"]
        arrow = "↓" if delta < 0 else "↑" if delta > 0 else "→"
        text += f" trend {arrow}{abs(delta):.2f}/{k}it"
    if m["diverged"]:
        text += f" diverged {m['diverged']}"
    if m["skipped_update"]:
        text += " update skipped"
    return text
