"""Checkpoints: one ``torch.save`` dict of ``state_dict``s plus plain data.

The payload is serialized in memory, written to a temporary file beside the
checkpoint, flushed to disk (``fsync``) and then ``os.replace``d into place,
so a crash, a kill or a full disk never leaves a half-written checkpoint: the
previous one stays intact. Loaded with ``weights_only=True``: no pickled
objects, ever.

Every checkpoint carries ``format_version``. A checkpoint from a newer mjrl
is refused with a message rather than misread.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import torch

from mjrl.errors import CheckpointError

FORMAT_VERSION = 1
NAME = "checkpoint.pt"


def path_of(path: str | Path) -> Path:
    """The checkpoint file of a run directory, or ``path`` itself if it is a file."""
    path = Path(path)
    return path / NAME if path.is_dir() else path


def save(path: str | Path, payload: dict) -> None:
    """Write ``payload`` (plus ``format_version``) atomically to ``path``."""
    path = Path(path)
    buf = io.BytesIO()
    torch.save({"format_version": FORMAT_VERSION, **payload}, buf)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(buf.getbuffer())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:  # a full disk, or a second Ctrl-C mid-write
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        if not isinstance(exc, OSError):
            raise
        kept = "the previous checkpoint is intact" if path.exists() else "no checkpoint was kept"
        raise CheckpointError(
            f"could not write checkpoint {path}: {exc.strerror or exc}; {kept}. Free disk "
            f"space or fix the directory, then continue with `mjrl train --resume {path.parent}`"
        ) from None
    _fsync_dir(path.parent)


def _fsync_dir(directory: Path) -> None:
    """Make the rename itself durable (best effort; not every OS allows it)."""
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


def load(path: str | Path) -> dict:
    """Read a checkpoint file (or a run directory's ``checkpoint.pt``)."""
    path = path_of(path)
    if not path.exists():
        raise CheckpointError(
            f"checkpoint {path} does not exist; train first with `mjrl train`, or give the "
            "run directory that holds checkpoint.pt"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(
            f"checkpoint {path} is unreadable ({type(exc).__name__}); it may be truncated "
            "or not a checkpoint: retrain, or resume from an intact copy"
        ) from None
    version = payload.get("format_version") if isinstance(payload, dict) else None
    if not isinstance(version, int) or isinstance(version, bool):
        raise CheckpointError(
            f"{path} is not an mjrl checkpoint (no format_version); give the checkpoint.pt "
            "that `mjrl train` wrote"
        )
    if version > FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format version {version}, newer than this mjrl "
            f"understands ({FORMAT_VERSION}); upgrade mjrl (pip install -U mjrl) to read it"
        )
    return payload
