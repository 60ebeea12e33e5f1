"""Whole-file writes: a reader, a crash or a full disk sees the old file or the new one.

`write_bytes` writes into a temporary file beside the target, named
``.<name>.<pid>.tmp`` (one per process, so two writers never share one),
flushes it to disk (``fsync``), ``os.replace``s it onto the target and then
fsyncs the directory, so that the rename itself survives a power cut. On any
failure the temporary file is removed and the exception goes on (an
``OSError`` keeps its ``errno`` and ``strerror``); the target is untouched.

A process killed between creating and renaming its temporary file leaves it
behind. `remove_stale`, which every write calls first, removes the temporary
files of a target whose process no longer exists.
"""

from __future__ import annotations

import glob
import os
from pathlib import Path


def temporary(path: Path) -> Path:
    """This process's temporary file for ``path``."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def write_bytes(path: str | Path, data: bytes | bytearray | memoryview) -> None:
    """Replace ``path`` by ``data`` atomically and durably (see the module docstring)."""
    path = Path(path)
    remove_stale(path)
    tmp = temporary(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk, or a second Ctrl-C mid-write
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise
    fsync_dir(path.parent)


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def fsync_dir(directory: Path) -> None:
    """Make a rename in ``directory`` durable (best effort; not every OS allows it)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def remove_stale(path: str | Path) -> None:
    """Remove the temporary files of ``path`` left by processes that have ended.

    Matches ``.<name>.<pid>.tmp`` and the recorder's older ``.<name>.<pid>.<k>.tmp``.
    """
    path = Path(path)
    prefix = f".{path.name}."
    try:
        found = list(path.parent.glob(glob.escape(prefix) + "*.tmp"))
    except OSError:
        return
    for tmp in found:
        pid = tmp.name[len(prefix):].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # another user's process, or not ours to judge: leave its file
    return True
