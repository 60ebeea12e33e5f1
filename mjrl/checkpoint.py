"""Checkpoints: one ``torch.save`` dict of ``state_dict``s plus plain data.

The payload is serialized in memory and written with `mjrl.atomic.write_bytes`
(a temporary file of this process, ``fsync``, ``os.replace``), so a crash, a
kill or a full disk never leaves a half-written checkpoint: the previous one
stays intact. Loaded with ``weights_only=True``: no pickled
objects, ever.

Every checkpoint carries ``format_version``. A checkpoint from a newer mjrl
is refused with a message rather than misread.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import torch

from mjrl import atomic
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
    try:
        atomic.write_bytes(path, buf.getbuffer())
    except OSError as exc:
        kept = "the previous checkpoint is intact" if path.exists() else "no checkpoint was kept"
        raise CheckpointError(
            f"could not write checkpoint {path}: {exc.strerror or exc}; {kept}. Free disk "
            f"space or fix the directory, then continue with `mjrl train --resume {path.parent}`"
        ) from None


def load(path: str | Path) -> dict:
    """Read a checkpoint file (or a run directory's ``checkpoint.pt``)."""
    path = path_of(path)
    if not path.exists():
        raise CheckpointError(
            f"checkpoint {path} does not exist; train first with `mjrl train`, or give the "
            "run directory that holds checkpoint.pt"
        )
    try:
        with warnings.catch_warnings():
            # torch warns before reading a plain pickle (not its zip format) of another
            # protocol; such a file is refused below with its own message either way
            warnings.filterwarnings("ignore", message="Detected pickle protocol",
                                    category=UserWarning)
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
