"""Tabular models: transition, cost, start, observation and terminal arrays; the chain and
the three-action maze."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

L, R = 0, 1  # the chain's actions


@dataclass
class TabularModel:
    """An MDP (``O`` = None: the observation is the state) or a POMDP."""

    T: np.ndarray
    c: np.ndarray
    start: np.ndarray
    horizon: int
    O: np.ndarray | None = None
    discount: float = 1.0
    terminal: np.ndarray | None = None

    def __post_init__(self):
        self.T, self.c = np.asarray(self.T, float), np.asarray(self.c, float)
        self.start = np.asarray(self.start, float)
        A, S, _ = self.T.shape
        if self.O is None:
            self.O = np.eye(S)
        self.O = np.asarray(self.O, float)
        self.terminal = (np.zeros(S, bool) if self.terminal is None
                         else np.asarray(self.terminal, bool))
        for name, arr, axis in (("T", self.T, -1), ("start", self.start, -1), ("O", self.O, -1)):
            if not np.allclose(arr.sum(axis), 1.0):
                raise ValueError(f"{name} rows must sum to 1")
        if self.c.shape != (A, S):
            raise ValueError(f"c must have shape {(A, S)}, not {self.c.shape}")
        if self.terminal.shape != (S,):
            raise ValueError(f"terminal must have shape {(S,)}, not {self.terminal.shape}")
        if np.any(self.start[self.terminal] > 0):
            raise ValueError("an episode cannot start in a terminal state")

    @property
    def n_states(self) -> int:
        return self.T.shape[1]

    @property
    def n_actions(self) -> int:
        return self.T.shape[0]

    @property
    def n_obs(self) -> int:
        return self.O.shape[1]

    @property
    def fully_observable(self) -> bool:
        return self.O.shape == (self.n_states, self.n_states) and np.allclose(
            self.O, np.eye(self.n_states))


def chain(start_state: int = 3, horizon: int = 5, fail_prob: float = 0.0,
          observe: str = "state", discount: float = 1.0) -> TabularModel:
    """The 5-state chain: states 1..5, actions L/R moving one step, saturating.

    Cost 1 per step, except L from state 1, which costs 0. ``start_state`` is
    1-based. With ``fail_prob`` an action does nothing with that probability.
    ``observe="lr"`` gives the partially observable version: o in {l, r} with
    P(l | state) = 1, .75, .5, .25, 0.
    """
    S = 5
    T = np.zeros((2, S, S))
    for i in range(S):
        for a, j in ((L, max(i - 1, 0)), (R, min(i + 1, S - 1))):
            T[a, i, j] += 1.0 - fail_prob
            T[a, i, i] += fail_prob
    c = np.ones((2, S))
    c[L, 0] = 0.0
    start = np.zeros(S)
    start[start_state - 1] = 1.0
    if observe == "state":
        O = None
    elif observe == "lr":
        p_l = np.array([1.0, 0.75, 0.5, 0.25, 0.0])
        O = np.stack([p_l, 1.0 - p_l], 1)
    else:
        raise ValueError(f"observe must be 'state' or 'lr', not {observe!r}")
    return TabularModel(T, c, start, horizon, O, discount)


def three_action_maze(horizon: int = 6, discount: float = 0.9) -> TabularModel:
    """A 5-state MDP with 3 actions, stochastic moves and a terminal goal.

    States 0..3 on a line and the goal 4 (terminal). Actions: 0 back (to
    max(s - 1, 0)), 1 stay, 2 forward (to s + 1; from 3 into the goal); each
    move succeeds with probability .8 and otherwise stays. Per step: back
    costs 1, stay 0.25 + 0.75 s, forward 1.5 (a cost now for no cost later).
    Episodes start in 0, 1, 2 or 3 with probabilities .2, .3, .3, .2, and end in the
    goal or at the horizon.
    """
    S, A = 5, 3
    T = np.zeros((A, S, S))
    for s in range(S):
        for a, target in ((0, max(s - 1, 0)), (1, s), (2, min(s + 1, S - 1))):
            T[a, s, target] += 0.8
            T[a, s, s] += 0.2
    c = np.zeros((A, S))
    c[0], c[1], c[2] = 1.0, 0.25 + 0.75 * np.arange(S), 1.5
    start = np.array([0.2, 0.3, 0.3, 0.2, 0.0])
    terminal = np.array([False, False, False, False, True])
    return TabularModel(T, c, start, horizon, None, discount, terminal)


