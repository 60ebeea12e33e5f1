"""Write episodes and training curves to a rerun ``.rrd`` file that is always complete.

A finished ``.rrd`` cannot be appended to, and a file whose writer dies before
closing has no footer (``rerun rrd verify`` rejects it). So `Recording` keeps
what it has recorded in memory (float32 poses; docs/performance.md has the
sizes) and `Recording.write` rewrites the whole file: encoded in memory (footer
included), written to a temporary file in the same directory, then
``os.replace``-d onto the target (`mjrl.atomic`). The path therefore only ever
holds a complete, valid recording: the previous one or the new one, even if
the process is killed mid-write.

During training, `RunRecorder` rewrites ``episodes.rrd`` each time it records
episodes (every ``--record-every`` iterations, and the final policy). Training
curves collected since then reach the file at the next write, or at
`RunRecorder.flush` / `RunRecorder.close`, which an interrupt handler may call
at any time (it is idempotent and never leaves a broken file)::

    recorder = RunRecorder(run_dir / "episodes.rrd", learner, every=10, episodes=3)
    for ...:
        recorder.on_iteration(metrics)      # stores the row; records if due
    recorder.record_policy(learner)         # the final policy
    recorder.close()                        # writes the curves; safe to call again
"""

from __future__ import annotations

import uuid
from pathlib import Path

import rerun as rr

from mjrl import atomic
from mjrl.learner import evaluate
from mjrl.viz.blueprint import build_blueprint
from mjrl.viz.curves import curve_entities, log_curves
from mjrl.viz.episodes import Episode, episodes_from_trajectories, log_episode, task_names


class Recording:
    """Episodes of one task plus training curves, saved as one rerun recording.

    Args:
        path: the ``.rrd`` file to (re)write.
        task: the `mjrl.Task` whose model is drawn.
        name: recording name shown in the viewer (default: the task name).
    """

    def __init__(self, path: str | Path, task, name: str | None = None,
                 application_id: str = "mjrl"):
        self.path = Path(path)
        self.task = task
        self.name = name or task.name
        self.application_id = application_id
        self.recording_id = str(uuid.uuid4())  # kept across rewrites: the same recording
        self.episodes: list[Episode] = []
        self.metrics: list[dict] = []

    def add_trajectories(self, traj, iteration: int) -> list[Episode]:
        """Add every episode of a `Trajectories` batch, labelled with ``iteration``."""
        eps = episodes_from_trajectories(self.task, traj, iteration)
        self.episodes = [e for e in self.episodes if e.iteration != iteration] + eps
        return eps

    def recorded_iterations(self) -> list[int]:
        return sorted({e.iteration for e in self.episodes})

    def write(self) -> Path:
        """Write everything recorded so far; the file is replaced atomically.

        rerun encodes the recording into memory (its footer included); the bytes
        reach the disk through `mjrl.atomic.write_bytes`, so a full disk or a
        read-only directory raises an ``OSError`` naming the cause, and the
        previous file stays as it was.
        """
        model = self.task.model
        rec = rr.RecordingStream(self.application_id, recording_id=self.recording_id)
        stream = rr.binary_stream(rec)
        try:
            curves = _curve_entities(self.metrics)
            rec.send_blueprint(build_blueprint(model, self.episodes, curves),
                               make_active=False, make_default=True)
            rec.send_recording_name(self.name)
            actions, observations = task_names(self.task)
            for ep in self.episodes:
                log_episode(rec, model, ep, actions, observations)
            log_curves(rec, self.metrics)
            rec.flush()
        finally:
            rec.disconnect()  # ends the stream: the footer
        data = stream.read() or b""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic.write_bytes(self.path, data)
        return self.path


def _curve_entities(rows: list[dict]) -> dict[str, str]:
    return {k: v[0] for k, v in curve_entities(rows).items()}


def record_trajectories(path: str | Path, task, traj, iteration: int = 0,
                        metrics: list[dict] | None = None) -> Path:
    """Record every episode of ``traj`` (and optionally training ``metrics``) into ``path``."""
    recording = Recording(path, task)
    recording.add_trajectories(traj, iteration)
    recording.metrics = list(metrics or [])
    return recording.write()


class RunRecorder:
    """The training loop's recorder: episodes every ``every`` iterations, curves always.

    Args:
        path: the run's ``episodes.rrd``.
        learner: the `mjrl.learner.Learner` being trained (its task is drawn).
        every: record evaluation episodes every this many iterations; 0 = only the final policy.
        episodes: deterministic evaluation episodes per recording; 0 disables recording.
        threads: simulator threads for the evaluation episodes.
    """

    def __init__(self, path: str | Path, learner, every: int = 0, episodes: int = 3,
                 threads: int | None = None):
        self.recording = Recording(path, learner.task)
        self.learner = learner
        self.every = int(every)
        self.episodes = int(episodes)
        self.threads = threads
        self._dirty = False

    @property
    def enabled(self) -> bool:
        return self.episodes > 0

    @property
    def path(self) -> Path:
        return self.recording.path

    def due(self, metrics: dict) -> bool:
        """Whether the iteration of ``metrics`` records the policy."""
        return self.enabled and bool(self.every) and int(metrics["iteration"]) % self.every == 0

    def on_iteration(self, metrics: dict, learner=None) -> None:
        """Store one iteration's metrics row; record the policy (``learner``'s, default
        the recorder's learner) if this iteration is due."""
        if not self.enabled:
            return
        self.recording.metrics.append(dict(metrics))
        self._dirty = True
        if self.due(metrics):
            self.record_policy(learner or self.learner, int(metrics["iteration"]))

    def record_policy(self, learner=None, iteration: int | None = None) -> None:
        """Record ``episodes`` deterministic episodes of the current policy and write the file.

        Skipped when this iteration is already recorded (the same seed gives the same episodes).
        """
        if not self.enabled:
            return
        learner = learner or self.learner
        it = learner.iteration if iteration is None else int(iteration)
        if it not in self.recording.recorded_iterations():
            traj = evaluate(learner, self.episodes, threads=self.threads)
            self.recording.add_trajectories(traj, it)
            self._dirty = True
        self.flush()

    def flush(self) -> None:
        """Write what is pending (curves, episodes); afterwards the file is complete and valid."""
        if self.enabled and self._dirty:
            self._dirty = False
            self.recording.write()

    def close(self) -> None:
        """Same as `flush`; idempotent, safe from a signal handler or a ``finally``."""
        self.flush()
