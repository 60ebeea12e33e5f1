"""Exceptions for mistakes a user can fix, and the interruption of a run.

Every `MjrlError` carries a message that names the offending thing and how to
fix it. The CLI prints that message on one line and exits with status 2.

`TrainingInterrupted` is not a mistake: it reports that SIGINT or SIGTERM
stopped a training run, where its checkpoint is and how to continue it. It
subclasses `KeyboardInterrupt`, so code that already handles Ctrl-C keeps
working; the CLI exits with 128 + the signal number (130 for SIGINT, 143 for
SIGTERM), as a shell does for a process killed by that signal.
"""

from __future__ import annotations

import signal
import sys


class MjrlError(Exception):
    """Base class: a user-fixable problem, reported without a traceback."""


class UnknownTaskError(MjrlError):
    """A task name that no built-in task or plugin provides."""


class ConfigError(MjrlError):
    """A malformed config file, an unknown key or an out-of-range value."""


class PluginError(MjrlError):
    """A task plugin that fails to load or violates the Task contract."""


class CheckpointError(MjrlError):
    """A checkpoint that is missing, unreadable or incompatible."""


class RunDirError(MjrlError):
    """A run directory that cannot be used (exists, not writable, disk full, ...)."""


class TrainingError(MjrlError):
    """Training cannot go on (for example, repeated non-finite gradients)."""


class ExportError(MjrlError):
    """A policy that cannot be exported to a file, or an exporter that is not installed."""


class RecordingError(MjrlError):
    """A recording (.rrd) that is missing or unreadable, or a replay that cannot render."""


def user_error_exit(prog: str, main, argv=None) -> int:
    """Run ``main(argv)`` (the CLI's command, or a benchmark script's ``main``): a `MjrlError`
    (an unknown task, a bad ``--set``) or a ``SystemExit`` carrying a message becomes
    that message on one line of stderr and the exit status 2, without a traceback.
    Returns the exit status: ``main``'s own if it returns an int, else 0."""
    try:
        status = main(argv)
        return status if isinstance(status, int) else 0
    except MjrlError as exc:
        message = f"{prog}: error: {exc}"
    except SystemExit as exc:
        if not isinstance(exc.code, str):  # argparse's own exit 2, or a status
            raise
        message = exc.code
    print(" ".join(message.split()), file=sys.stderr)
    return 2


def interrupted_while_importing() -> None:
    """In the ``mjrl`` command, a Ctrl-C while its modules are still importing ends it
    with one line and status 130 (a traceback through torch's imports says nothing);
    anywhere else (``import mjrl`` in a program) this returns and the caller re-raises."""
    argv0 = sys.argv[0] if sys.argv else ""
    command = (argv0.replace("\\", "/").rsplit("/", 1)[-1] in ("mjrl", "mjrl.exe")
               or list(getattr(sys, "orig_argv", [])[1:3]) == ["-m", "mjrl.cli"])
    if command:
        print("mjrl: interrupted", file=sys.stderr)
        raise SystemExit(130)


class TrainingInterrupted(KeyboardInterrupt):
    """A signal stopped a training run.

    Attributes:
        signum: the signal (``signal.SIGINT`` or ``signal.SIGTERM``).
        run_dir: the run directory.
        iteration: the iteration the checkpoint holds (None: no checkpoint yet).
        abandoned: True when a second signal abandoned the iteration in
            progress; the checkpoint is then the last one written before it.
    """

    def __init__(self, signum: int, run_dir, iteration: int | None, abandoned: bool = False):
        self.signum, self.run_dir = int(signum), run_dir
        self.iteration, self.abandoned = iteration, abandoned
        super().__init__(self.message)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    @property
    def message(self) -> str:
        name = signal.Signals(self.signum).name
        ckpt = f"{self.run_dir}/checkpoint.pt"
        if self.abandoned and self.iteration is None:
            return (f"interrupted by {name} again: the iteration in progress was abandoned "
                    "before any checkpoint was written; start the run again with "
                    f"`mjrl train --out {self.run_dir} --overwrite`")
        if self.abandoned:
            what = (f"interrupted by {name} again: the iteration in progress was abandoned; "
                    f"the checkpoint {ckpt} (iteration {self.iteration}) is intact")
        else:
            what = f"interrupted by {name}: checkpoint {ckpt} written at iteration {self.iteration}"
        return f"{what}. Continue with: mjrl train --resume {self.run_dir}"
