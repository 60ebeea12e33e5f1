"""Training curves: one ``metrics.jsonl`` row per iteration, on an ``iteration`` timeline.

=====================================  ==========================================
entity                                 metrics.jsonl key
=====================================  ==========================================
``training/episode_cost/{mean,min,max}``  ``cost_mean``, ``cost_min``, ``cost_max``
``training/grad_norm``                 ``grad_norm`` (before clipping)
``training/log_std``                   ``log_std_mean`` (policy log-std, mean over actions)
``training/explained_variance``        ``explained_variance`` (of the baseline)
``training/env_steps``                 ``env_steps`` (cumulative)
``training/wall_seconds``              ``wall_seconds`` (since the run started)
``training/score/<key>``               every key containing ``score`` (mirror tasks)
=====================================  ==========================================

A key missing from the rows is skipped; the ``iteration`` timeline is the row's
``iteration`` value (1 after the first update).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import rerun as rr

CURVES: dict[str, tuple[str, str]] = {  # metrics key -> (entity, series name)
    "cost_mean": ("training/episode_cost/mean", "mean episode cost"),
    "cost_min": ("training/episode_cost/min", "min episode cost"),
    "cost_max": ("training/episode_cost/max", "max episode cost"),
    "grad_norm": ("training/grad_norm", "gradient norm"),
    "log_std_mean": ("training/log_std", "policy log-std"),
    "explained_variance": ("training/explained_variance", "baseline explained variance"),
    "env_steps": ("training/env_steps", "env steps"),
    "wall_seconds": ("training/wall_seconds", "wall-clock seconds"),
}
COLORS = {"training/episode_cost/mean": [31, 119, 180], "training/episode_cost/min": [44, 160, 44],
          "training/episode_cost/max": [214, 39, 40]}


def curve_entities(rows: list[dict]) -> dict[str, tuple[str, str]]:
    """The curves present in ``rows``: metrics key -> (entity path, series name)."""
    keys = {k for row in rows for k, v in row.items() if isinstance(v, (int, float))}
    out = {k: v for k, v in CURVES.items() if k in keys}
    for k in sorted(keys):
        if "score" in k:
            out[k] = (f"training/score/{rr.escape_entity_path_part(k)}", k.replace("_", " "))
    return out


def log_curves(rec: rr.RecordingStream, rows: list[dict]) -> dict[str, str]:
    """Log every curve of ``rows`` with one ``send_columns`` each. Returns key -> entity."""
    logged = {}
    for key, (entity, name) in curve_entities(rows).items():
        sel = [r for r in rows if isinstance(r.get(key), (int, float)) and "iteration" in r]
        if not sel:
            continue
        its = np.array([int(r["iteration"]) for r in sel], dtype=np.int64)
        vals = np.array([float(r[key]) for r in sel], dtype=np.float64)
        style = {"colors": [COLORS[entity]]} if entity in COLORS else {}
        rec.log(entity, rr.SeriesLines(names=[name], **style), static=True)
        rec.send_columns(entity, indexes=[rr.TimeColumn("iteration", sequence=its)],
                         columns=rr.Scalars.columns(scalars=vals))
        logged[key] = entity
    return logged


def read_metrics(path: str | Path) -> list[dict]:
    """Rows of a ``metrics.jsonl`` file; a truncated last line (interrupted run) is dropped."""
    rows = []
    for line in Path(path).read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows
