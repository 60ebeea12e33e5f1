"""The run directory and its files.

A run directory holds ``config.toml`` (the config the run uses),
``metrics.jsonl`` (`MetricsLog`: one line per iteration), ``checkpoint.pt``
(`mjrl.checkpoint`), ``episodes.rrd`` (`mjrl.viz.recorder`) and ``mujoco.log``
(`mujoco_log`: MuJoCo's own warnings). `prepare_run_dir` makes a fresh one and
refuses to clobber an existing run; `writing` turns a failed write (a full
disk, a read-only directory) into a `RunDirError` that names the file and says
whether the checkpoint in the directory is intact.

One process at a time writes a run: `RunLock` is an exclusive ``flock`` on the
directory's ``.lock`` file, taken before anything in it changes and held until
the run ends. A second process is refused with a `RunDirError` naming the
holder; the kernel releases the lock of a process that dies, however it dies,
so a killed run never blocks its resume.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import fields
from datetime import datetime
from pathlib import Path

import mujoco

from mjrl import atomic, checkpoint
from mjrl.config import BEFORE_OPTIONS, TrainConfig, is_run_config, read_toml, to_toml
from mjrl.errors import RunDirError

try:
    import fcntl
except ImportError:  # not POSIX: runs are not locked
    fcntl = None

LOCK = ".lock"
# What --overwrite removes: the files a run writes, and the temporary files of
# writes that a kill interrupted (`mjrl.atomic`; older mjrl wrote NAME.tmp).
RUN_FILES = ("metrics.jsonl", checkpoint.NAME, "episodes.rrd", "config.toml")
TEMPORARY_FILES = (".*.tmp", checkpoint.NAME + ".tmp", "metrics.jsonl.tmp")


def default_run_dir(task: str) -> Path:
    return Path("runs") / f"{task}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


def check_writable(run_dir: Path) -> None:
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise RunDirError(
            f"cannot write to run directory {run_dir} ({exc.strerror or exc}); choose "
            "another --out, or fix its permissions or free space"
        ) from None


def prepare_run_dir(run_dir: Path, overwrite: bool) -> RunLock:
    """Make a fresh run directory and lock it; refuse to clobber an existing run.

    Returns the held `RunLock` (release it when the run ends).
    """
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(f"{run_dir} exists and is not a directory; choose another --out")
    try:
        used = run_dir.is_dir() and any(p.name != LOCK for p in run_dir.iterdir())
    except OSError as exc:
        raise RunDirError(f"cannot read run directory {run_dir} ({exc.strerror}); "
                          "choose another --out") from None
    if used and not overwrite:
        raise RunDirError(
            f"run directory {run_dir} already exists; continue it with "
            f"`mjrl train --resume {run_dir}`, replace it with --overwrite, or choose "
            "another --out"
        )
    check_writable(run_dir)
    lock = RunLock(run_dir).acquire()
    try:
        with writing(run_dir):
            for name in RUN_FILES:
                (run_dir / name).unlink(missing_ok=True)
            for pattern in TEMPORARY_FILES:
                for path in run_dir.glob(pattern):
                    path.unlink(missing_ok=True)
    except BaseException:
        lock.release()
        raise
    return lock


class RunLock:
    """The exclusive lock of a run directory: an ``flock`` on its `LOCK` file.

    The holder writes its pid and command line into the file, so that a
    process refused the lock can say who holds it. Usable as a context manager.
    """

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        """Take the lock, or raise `RunDirError` naming the process that holds it."""
        if fcntl is None or self._fd is not None:
            return self
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise RunDirError(
                f"cannot write to run directory {self.run_dir} ({exc.strerror or exc}); "
                "choose another --out, or fix its permissions or free space") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _read_holder(fd)
            os.close(fd)
            raise RunDirError(
                f"run directory {self.run_dir} is in use by {holder}: one process at a time "
                "may write a run; wait for it to end (or stop it), then try again"
            ) from None
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {_command()}\n".encode())
        except OSError:
            pass  # the lock holds all the same; only the holder's name is missing
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _command() -> str:
    argv = list(sys.argv)
    if argv and Path(argv[0]).name in ("mjrl", "cli.py", "__main__.py"):
        argv = ["mjrl", *argv[1:]]
    return shlex.join(argv)[:300]


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 400, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    pid, _, command = text.partition(" ")
    if not pid.isdigit():
        return "another process"
    return f"process {pid} ({command})" if command else f"process {pid}"


@contextmanager
def writing(path: Path) -> Iterator[None]:
    """Turn an OSError while writing ``path`` into a `RunDirError` naming it."""
    try:
        yield
    except OSError as exc:
        run_dir = path if path.is_dir() else path.parent
        if (run_dir / checkpoint.NAME).exists():
            fix = (f"the checkpoint in it is intact: free disk space or fix the directory, "
                   f"then continue with `mjrl train --resume {run_dir}`")
        else:
            fix = "free disk space or fix the directory, then run again with --overwrite"
        raise RunDirError(f"could not write {path}: {exc.strerror or exc}; {fix}") from None


MUJOCO_LOG = "mujoco.log"


@contextmanager
def mujoco_log(path: Path | None) -> Iterator[None]:
    """Send MuJoCo's own log (e.g. its "Nan, Inf or huge value in QACC" warning when
    an episode diverges, which mjrl flags and counts itself) to ``path`` in the run
    directory while training or evaluating, instead of MUJOCO_LOG.TXT in the working
    directory, and not to the console (mjrl counts and reports the divergences itself);
    ``None`` turns it off. The previous log settings
    come back afterwards. MuJoCo < 4 has no such setting and keeps its own file."""
    log_config = getattr(mujoco, "MjLogConfig", None)
    if log_config is None:
        yield
        return
    previous = log_config.get()
    current = log_config.get()
    if path is None:
        current.logto_console = current.logto_file = False
    else:  # the file only: a warning per diverged episode would bury mjrl's own lines
        current.logfile = str(path)
        current.logto_console = False
    current.set()
    try:
        yield
    finally:
        previous.set()


class MetricsLog:
    """``metrics.jsonl``: one JSON object per line, one line per iteration."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._fh = None

    def open(self) -> None:
        with writing(self.path):
            self._fh = open(self.path, "a")

    def append(self, metrics: dict) -> None:
        with writing(self.path):
            self._fh.write(json.dumps(metrics) + "\n")
            self._fh.flush()

    def sync(self) -> None:
        """Flush the lines to disk (before a checkpoint that counts them)."""
        if self._fh is not None:
            with writing(self.path):
                self._fh.flush()
                os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            try:
                self._fh.close()
            except OSError:
                pass  # already reported by append()
            self._fh = None

    def truncate(self, iteration: int) -> list[dict]:
        """Keep the lines of iterations 1..``iteration``; drop later and unreadable lines.

        A run killed after its checkpoint at ``iteration`` may have logged
        more iterations (or half a line); the resumed run redoes those, so
        they go. An unreadable line (torn, or damaged) is dropped on its own:
        the good lines after it stay. Returns the records kept, one per
        iteration, in the file's order; ``self.unreadable`` counts the lines
        dropped as unreadable.
        """
        kept: list[dict] = []
        seen: set[int] = set()
        self.unreadable = 0
        if self.path.exists():
            with writing(self.path):
                text = self.path.read_text(errors="replace")
            for line in text.splitlines():
                try:
                    record = json.loads(line)
                    it = int(record["iteration"])
                except (ValueError, KeyError, TypeError, IndexError, OverflowError):
                    self.unreadable += bool(line.strip())
                    continue
                if 1 <= it <= iteration and it not in seen:
                    seen.add(it)
                    kept.append(record)
        with writing(self.path):
            atomic.write_text(self.path, "".join(json.dumps(r) + "\n" for r in kept))
        return kept


def write_config(run_dir: Path, config: TrainConfig) -> None:
    """``config.toml``: the config the run in ``run_dir`` uses."""
    path = Path(run_dir) / "config.toml"
    with writing(path):
        atomic.write_text(path, to_toml(config))


def read_run_config(path: Path) -> TrainConfig:
    """The `TrainConfig` a run's ``config.toml`` holds (`write_config` wrote it: an option
    it leaves out is unset, or takes its `BEFORE_OPTIONS` value). Raises `ConfigError` if
    it is unreadable or invalid."""
    data = read_toml(path)
    if is_run_config(path):
        data = {**BEFORE_OPTIONS,
                **{f.name: None for f in fields(TrainConfig) if f.default is None}, **data}
    return TrainConfig().with_overrides(data, origin=str(path)).validate()
