"""Checkpoints: one ``torch.save`` dict of ``state_dict``s plus plain data.

Written to a temporary file that is then ``os.replace``d into place, so a
crash never leaves a half-written checkpoint. Loaded with
``weights_only=True``: no pickled objects, ever.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from mjrl.errors import CheckpointError

FORMAT_VERSION = 1


def save(path: str | Path, payload: dict) -> None:
    path = Path(path)
    payload = {"format_version": FORMAT_VERSION, **payload}
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as fh:
            torch.save(payload, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise CheckpointError(f"could not write checkpoint {path}: {exc.strerror or exc}") from None


def load(path: str | Path) -> dict:
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.exists():
        raise CheckpointError(f"checkpoint {path} does not exist; train first with `mjrl train`")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(
            f"checkpoint {path} is unreadable ({type(exc).__name__}); it may be truncated "
            "or not a checkpoint: retrain, or resume from an intact copy"
        ) from None
    if not isinstance(payload, dict) or "format_version" not in payload:
        raise CheckpointError(f"{path} is not an mjrl checkpoint")
    if payload["format_version"] > FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format version {payload['format_version']}, newer than "
            f"this mjrl understands ({FORMAT_VERSION}); upgrade mjrl"
        )
    return payload
