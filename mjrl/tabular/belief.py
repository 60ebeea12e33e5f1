"""The exact belief filter of a POMDP: Bayes' rule after each observation, the
transition after each action."""

from __future__ import annotations

import numpy as np

from mjrl.tabular.models import TabularModel


def belief_predict(model: TabularModel, belief: np.ndarray, action: int) -> np.ndarray:
    """After acting: b'(j) = sum_i b(i) T_a[i, j]."""
    return belief @ model.T[action]


def belief_update(model: TabularModel, belief: np.ndarray, observation: int) -> np.ndarray:
    """After observing o: b'(i) = b(i) P(o | i) / sum_k b(k) P(o | k) (Bayes' rule)."""
    post = belief * model.O[:, observation]
    z = post.sum()
    if z <= 0:
        raise ValueError(f"observation {observation} has probability 0 under the belief")
    return post / z


def belief_filter(model: TabularModel, steps, belief: np.ndarray | None = None) -> list:
    """Track the belief through ``steps``, a list of ("act", a) and ("observe", o).

    Returns the belief after each step (the prior is ``belief``, default ``start``).
    """
    b = model.start.copy() if belief is None else np.asarray(belief, float)
    out = []
    for kind, value in steps:
        if kind == "act":
            b = belief_predict(model, b, value)
        elif kind == "observe":
            b = belief_update(model, b, value)
        else:
            raise ValueError(f"step kind must be 'act' or 'observe', not {kind!r}")
        out.append(b)
    return out
