"""Learning curves as figures (matplotlib): seeds grouped, median and interquartile band.

One style for every learning-curve figure (`mjrl plot`, ``bench/learning.py``):
each seed's curve faint, the median over seeds bold and the interquartile range
(25th to 75th percentile over seeds) shaded. Seeds rarely sample at the same
env steps (episodes that terminate early end iterations at other counts), so
the median and the band are taken on a common grid, each seed's curve
interpolated linearly, over the env steps that every seed of the group
reached.

`runs_figure` draws ``mjrl plot``'s figure from run directories: each run's
``metrics.jsonl``, grouped by ``config.toml`` (runs whose configs differ only
in the seed, or in options that do not change what is learned, are one group).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from mjrl.errors import ConfigError, MjrlError

COLORS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
          "tab:pink", "tab:gray", "tab:olive", "tab:cyan"]
# Options that say how a run ran, not what it learned: runs differing only in these
# (and the seed) are seeds of one config.
RUN_ONLY = ("seed", "threads", "update_threads", "backend", "address", "workers",
            "eval_episodes", "record_episodes", "record_every", "checkpoint_every",
            "max_skipped_updates", "iterations", "max_env_steps")
GRID_POINTS = 200
LABEL_PARTS = 4  # a group's label names at most this many differing options


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    try:
        import matplotlib
    except ImportError:
        raise MjrlError("drawing curves needs matplotlib: pip install 'mjrl[plot]' (or "
                        "pip install matplotlib)") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def seed_band(curves: list[tuple[np.ndarray, np.ndarray]], points: int = GRID_POINTS):
    """(grid, 25th, 50th, 75th percentile over seeds) of ``curves`` [(x, y), ...]:
    each curve interpolated onto ``points`` env steps between the largest first x
    and the smallest last x of the curves (the range every seed covers)."""
    lo = max(float(x[0]) for x, _ in curves)
    hi = min(float(x[-1]) for x, _ in curves)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    ys = np.array([np.interp(grid, x, y) for x, y in curves])
    q25, q50, q75 = np.percentile(ys, [25, 50, 75], axis=0)
    return grid, q25, q50, q75


def draw_seeds(ax, curves: list[tuple[np.ndarray, np.ndarray]], color: str, label: str,
               median_color: str | None = None) -> None:
    """Each seed faint, the median bold, the interquartile band shaded, in ``color``;
    the legend names ``label`` with the number of seeds."""
    for x, y in curves:
        ax.plot(x, y, lw=0.8, alpha=0.35, color=color)
    grid, q25, q50, q75 = seed_band(curves)
    n = len(curves)
    if n > 1:
        ax.fill_between(grid, q25, q75, color=color, alpha=0.22, lw=0)
    ax.plot(grid, q50, lw=2.5, color=median_color or color,
            label=f"{label}: median of {n} seeds" if n > 1 else f"{label} (1 seed)")


def finish(fig, ax, path: str | Path, xlabel: str, ylabel: str, title: str) -> Path:
    """Label the axes, add the legend (with what the band and the faint lines are) and
    save the figure to ``path``."""
    from matplotlib.patches import Patch

    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(color="gray", alpha=0.3, lw=0, label="band: interquartile range"),
                Patch(color="none", label="faint lines: each seed")]
    ax.legend(handles=handles, fontsize="small", framealpha=0.7)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


# --- mjrl plot: runs from their directories ------------------------------------------

@dataclass
class Run:
    """One run directory: its config's values and its metrics rows."""

    path: Path
    config: dict
    rows: list[dict] = field(repr=False)

    def curve(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        rows = [r for r in self.rows if isinstance(r.get(key), (int, float))
                and isinstance(r.get("env_steps"), (int, float))]
        return (np.array([r["env_steps"] for r in rows], dtype=float),
                np.array([r[key] for r in rows], dtype=float))


def find_runs(paths: list[str | Path]) -> list[Run]:
    """The runs named by ``paths``: run directories, or folders whose subfolders are
    runs (``mjrl plot runs/compare``). Raises `ConfigError` for one that is neither."""
    from mjrl.config import read_toml
    from mjrl.viz.curves import read_metrics

    runs = []
    for given in map(Path, paths):
        if not given.is_dir():
            raise ConfigError(f"{given} is not a run directory (it should hold "
                              "metrics.jsonl and config.toml, as `mjrl train` writes)")
        dirs = [given] if (given / "metrics.jsonl").is_file() else sorted(
            d for d in given.iterdir() if (d / "metrics.jsonl").is_file())
        if not dirs:
            raise ConfigError(f"{given} holds no metrics.jsonl, nor do its subfolders: give "
                              "run directories written by `mjrl train`")
        for d in dirs:
            rows = [r for r in read_metrics(d / "metrics.jsonl") if "env_steps" in r]
            if not rows:
                raise ConfigError(f"{d}/metrics.jsonl has no iterations yet")
            config = read_toml(d / "config.toml") if (d / "config.toml").is_file() else {}
            runs.append(Run(d, config, rows))
    return runs


def _config_key(run: Run) -> tuple:
    from mjrl.config import TrainConfig

    defaults = {f.name: getattr(TrainConfig(), f.name) for f in fields(TrainConfig)}
    values = {**defaults, **run.config}
    return tuple((k, repr(values[k])) for k in sorted(values) if k not in RUN_ONLY)


def group_runs(runs: list[Run]) -> dict[str, list[Run]]:
    """Runs grouped by config (the seed and `RUN_ONLY` options aside), each group
    labelled by what sets it apart: the options whose values differ between groups
    (``task=hopper, optimizer=adam``), or the task when they all share one config."""
    groups: dict[tuple, list[Run]] = {}
    for run in runs:
        groups.setdefault(_config_key(run), []).append(run)
    keys = list(groups)
    differing = sorted((k for k, _ in keys[0] if len({dict(key)[k] for key in keys}) > 1),
                       key=lambda k: (k != "task", k))
    out = {}
    for key in keys:
        values = dict(key)
        parts = [f"{k}={_plain(values[k])}" for k in differing] or [_plain(values["task"])]
        if len(parts) > LABEL_PARTS:
            parts = [*parts[:LABEL_PARTS], f"+{len(parts) - LABEL_PARTS} more"]
        label = ", ".join(parts)
        out[label if label not in out else f"{label} ({len(out)})"] = groups[key]
    return out


def _plain(text: str) -> str:
    """A config value as a label shows it: strings unquoted, None as the task's."""
    if text == "None":
        return "task's"
    return text.strip("'\"") if text.startswith(("'", '"')) else text


METRICS = {
    "score": ("score_mean", "benchmark score, mean return of the iteration's sampled "
              "episodes\n(training batch: the stochastic policy)"),
    "cost": ("cost_mean", "episode cost, mean of the iteration's sampled episodes\n"
             "(training batch: the stochastic policy)"),
}


def runs_figure(runs: list[Run], path: str | Path, metric: str = "auto",
                title: str | None = None) -> tuple[dict[str, list[Run]], str]:
    """Draw the learning curves of ``runs`` into ``path``: per group of seeds the
    median and interquartile band of ``metric`` against env steps. ``metric``:
    "score" (mirrors: the benchmark's return), "cost", or "auto" (score when every
    run has one). Returns the groups and the metric drawn."""
    have_score = all(any("score_mean" in r for r in run.rows) for run in runs)
    if metric == "auto":
        metric = "score" if have_score else "cost"
    if metric == "score" and not have_score:
        missing = next(run.path for run in runs if not any("score_mean" in r for r in run.rows))
        raise ConfigError(f"{missing} has no benchmark score (its task mirrors no benchmark); "
                          "plot --metric cost")
    key, ylabel = METRICS[metric]
    groups = group_runs(runs)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    for i, (label, members) in enumerate(groups.items()):
        draw_seeds(ax, [run.curve(key) for run in members], COLORS[i % len(COLORS)], label)
    tasks = sorted({str(run.config.get("task", "?")) for run in runs})
    finish(fig, ax, path, "env steps", ylabel, title or ", ".join(tasks))
    return groups, metric


__all__ = ["RUN_ONLY", "Run", "draw_seeds", "find_runs", "finish", "group_runs", "pyplot",
           "runs_figure", "seed_band"]
