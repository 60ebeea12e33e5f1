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
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from mjrl import checkpoint
from mjrl.config import TrainConfig
from mjrl.errors import (
    CheckpointError,
    ConfigError,
    RunDirError,
    TrainingError,
    TrainingInterrupted,
)
from mjrl.learner import Learner, build, config_of, evaluate, iteration_step
from mjrl.rollout import torch_threads
from mjrl.rundir import (
    MUJOCO_LOG,
    MetricsLog,
    check_writable,
    default_run_dir,
    mujoco_log,
    prepare_run_dir,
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

    def on_iteration(self, trainer: Trainer, metrics: dict) -> None:
        with writing(self.path):
            self.recorder.on_iteration(metrics)

    def on_exit(self, trainer: Trainer, reason: str) -> None:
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
        self._t_start = time.perf_counter()

    # The signal handler: the first signal asks the loop to stop after the
    # current iteration; a second one abandons it at once.
    def _on_signal(self, signum, frame) -> None:
        if self.stop_signal is None:
            self.stop_signal = signum
            name = signal.Signals(signum).name
            sys.stderr.write(f"\nmjrl: {name} received: finishing the current iteration, then "
                             "writing a checkpoint (send it again to stop at once)\n")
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
            if cfg.max_env_steps:  # a step budget: the bar counts env steps
                bar = _progress(cfg.max_env_steps, self.progress, initial=self.env_steps,
                                unit="step")
            else:
                bar = _progress(cfg.iterations, self.progress, initial=learner.iteration)
            try:
                self.log.open()
                while learner.iteration < cfg.iterations and self.stop_signal is None \
                        and not (cfg.max_env_steps and self.env_steps >= cfg.max_env_steps):
                    self._iterate(sampler, bar)
                self.save_checkpoint()
                if self.stop_signal is not None:
                    reason = "interrupted"
                    raise TrainingInterrupted(self.stop_signal, self.run_dir, learner.iteration)
                bar.close()
                sampler.close()
                result = self._finish(threads)
                reason = "finished"
            except KeyboardInterrupt:
                reason = "interrupted"
                raise
            finally:
                bar.close()
                sampler.close()
                self.log.close()
                for cb in self.callbacks:
                    cb.on_exit(self, reason)
        return result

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
            bar.write(f"mjrl: iteration {learner.iteration}: non-finite loss ({m['loss']}) or "
                      f"gradient norm ({m['grad_norm']}); update skipped "
                      f"({self.consecutive_skips} in a row, limit {cfg.max_skipped_updates})",
                      file=sys.stderr)
            if self.consecutive_skips >= cfg.max_skipped_updates:
                kept = ("no checkpoint was written yet" if self.checkpoint_iteration is None
                        else f"the last good checkpoint is {self.checkpoint_path} "
                        f"(iteration {self.checkpoint_iteration})")
                raise TrainingError(
                    f"{self.consecutive_skips} consecutive updates had a non-finite loss or "
                    f"gradient; stopping: {kept}. Try a lower --lr or a --max-grad-norm, "
                    "in a new run"
                )
        elif learner.iteration % cfg.checkpoint_every == 0:
            self.save_checkpoint()

    def save_checkpoint(self) -> None:
        """Write everything needed to continue the run, atomically."""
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
        return result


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
    run_dir = prepare_run_dir(Path(run_dir or default_run_dir(config.task)), overwrite)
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
    ``iterations``); anything else would change the run, so it is refused.
    ``metrics.jsonl`` is cut back to the checkpoint's iteration first.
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
    payload = checkpoint.load(path)
    saved = config_of(payload, origin=str(path))
    cfg = saved.with_overrides(overrides or {}, origin="resume")
    changed = [k for k in (overrides or {}) if k not in RESUMABLE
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
    history = MetricsLog(run_dir / "metrics.jsonl").truncate(learner.iteration)
    write_config(run_dir, cfg)
    counters = payload.get("progress") or {"env_steps": sum(m["env_steps_iter"] for m in history)}
    callbacks = [*callbacks, RecorderCallback(run_dir, learner, history)]
    return Trainer(learner, run_dir, progress=progress, callbacks=callbacks, history=history,
                   counters=counters).run()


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
