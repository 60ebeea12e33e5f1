"""Statistics of learning results over seeds: IQM, bootstrap intervals, profiles.

Deep-RL results vary a lot from seed to seed, and a mean +- std over three seeds
says little. Following Agarwal et al., "Deep Reinforcement Learning at the Edge
of the Statistical Precipice" (NeurIPS 2021), results are summarized by

* the **interquartile mean** (IQM): the mean of the middle 50% of the runs
  (`iqm`), robust to one outlying seed, yet using more runs than the median;
* a **95% stratified-bootstrap confidence interval** (`bootstrap_interval`):
  the runs of each task are resampled with replacement, independently per task
  (the strata), and the interval is the percentile interval of the statistic
  over the resamples;
* **performance profiles** (`performance_profile`): the fraction of runs whose
  normalized score exceeds tau, for every tau, with bootstrap bands;
* the worst seed and the share of seeds that reach a target.

Arrays of scores are ``[runs, tasks]`` (each column one task's seeds) or ``[runs]``
for one task. Only numpy and scipy; no plotting here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def iqm(scores) -> float:
    """Interquartile mean of all finite entries: the mean after cutting 25% at each end.

    For n runs the cut is ``floor(0.25 n)`` runs at each end (scipy's ``trim_mean``),
    so up to three runs the IQM is the plain mean. NaN entries (missing runs) are
    left out."""
    x = np.asarray(scores, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan")
    # scipy.stats.trim_mean(x, 0.25)'s own arithmetic (the same partition and mean),
    # without its argument handling, which cost about 0.1 ms per call: the bootstrap
    # calls this 2000 times per interval
    low = int(0.25 * x.size)
    high = x.size - low
    return float(np.mean(np.partition(x, (low, high - 1))[low:high]))


def _as_matrix(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        return x[:, None]
    if x.ndim != 2:
        raise ValueError(f"scores must be [runs] or [runs, tasks], got shape {x.shape}")
    return x


def bootstrap_interval(scores, statistic: Callable[[np.ndarray], float] = iqm, *,
                       confidence: float = 0.95, reps: int = 2000,
                       rng: np.random.Generator | int | None = 0) -> tuple[float, float]:
    """Percentile interval of ``statistic`` under the stratified bootstrap.

    ``scores`` is ``[runs, tasks]``: each resample draws, for every task separately,
    as many runs as it has (with replacement), and applies ``statistic`` to the
    resampled ``[runs, tasks]`` array. ``[runs]`` is one task. NaN entries (a task
    with fewer runs) are never drawn; the resample keeps them as NaN.
    """
    x = _as_matrix(scores)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    columns = [col[np.isfinite(col)] for col in x.T]
    if any(c.size == 0 for c in columns):
        return float("nan"), float("nan")
    width = max(c.size for c in columns)
    values = np.empty(reps)
    sample = np.full((width, len(columns)), np.nan)
    for r in range(reps):
        for j, col in enumerate(columns):
            sample[:col.size, j] = col[gen.integers(0, col.size, col.size)]
        values[r] = statistic(sample)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def iqm_interval(scores, **kw) -> tuple[float, float, float]:
    """(IQM, low, high): the IQM of ``scores`` and its stratified-bootstrap interval."""
    low, high = bootstrap_interval(scores, iqm, **kw)
    return iqm(scores), low, high


def share_at_least(scores, target: float) -> float:
    """The fraction of runs whose score is at least ``target``."""
    x = np.asarray(scores, dtype=float).ravel()
    return float(np.mean(x >= target)) if x.size else float("nan")


def performance_profile(scores, taus) -> np.ndarray:
    """Fraction of all runs (every task's) whose score exceeds each tau, ``[len(taus)]``."""
    x = np.asarray(scores, dtype=float).ravel()
    x = x[np.isfinite(x)]
    taus = np.asarray(taus, dtype=float)
    return (x[None, :] > taus[:, None]).mean(1)


def profile_band(scores, taus, *, confidence: float = 0.95, reps: int = 2000,
                 rng: np.random.Generator | int | None = 0) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise stratified-bootstrap interval of `performance_profile` (low, high)."""
    x = _as_matrix(scores)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    columns = [col[np.isfinite(col)] for col in x.T]
    taus = np.asarray(taus, dtype=float)
    curves = np.empty((reps, len(taus)))
    for r in range(reps):
        draw = np.concatenate([c[gen.integers(0, c.size, c.size)] for c in columns if c.size])
        curves[r] = performance_profile(draw, taus)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(curves, [tail, 100 - tail], axis=0)
    return low, high
