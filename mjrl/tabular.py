"""Tabular MDPs and POMDPs with exact J(theta) and dJ/dtheta, for exactness tests.

A tabular model (the notes' "Different kinds of models") is

    T[a, i, j] = P(s' = j | s = i, a)       transition matrices T_a   [A, S, S]
    c[a, i]    = immediate cost of a in i   cost vectors c_a          [A, S]
    start[i]   = P(s_1 = i)                                           [S]
    O[i, k]    = P(o = k | s = i)           observation model (POMDP) [S, K]
    horizon H, discount gamma

A trajectory is tau = (o_1, a_1, ..., o_H, a_H) with hidden states s_1..s_H
(s_{H+1} is reached but not acted in). Small models can be solved exactly by
enumerating every trajectory with nonzero probability:

    J(theta)     = sum_tau P_theta(tau) sum_h gamma^(h-1) c(s_h, a_h)
    dJ/dtheta    = sum_tau P_theta(tau) c_gamma(tau) sum_h g_theta(a_h, o_h)   (form 1, exactly)

and, for fully observable models, by dynamic programming with the exact
action-value function (form 3 of the theorem with the true Q) — an independent
route to the same number. `sample` draws Monte-Carlo batches that go through
the very same `mjrl.estimators.psi` and `mjrl.reinforce.gradient_samples`
used for MuJoCo training.

States, actions and observations are 0-based indices here; the notes number
the chain's states 1..5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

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

    def __post_init__(self):
        self.T, self.c = np.asarray(self.T, float), np.asarray(self.c, float)
        self.start = np.asarray(self.start, float)
        A, S, _ = self.T.shape
        if self.O is None:
            self.O = np.eye(S)
        self.O = np.asarray(self.O, float)
        for name, arr, axis in (("T", self.T, -1), ("start", self.start, -1), ("O", self.O, -1)):
            if not np.allclose(arr.sum(axis), 1.0):
                raise ValueError(f"{name} rows must sum to 1")
        if self.c.shape != (A, S):
            raise ValueError(f"c must have shape {(A, S)}, not {self.c.shape}")

    @property
    def n_states(self) -> int:
        return self.T.shape[1]

    @property
    def n_actions(self) -> int:
        return self.T.shape[0]

    @property
    def n_obs(self) -> int:
        return self.O.shape[1]


def chain(start_state: int = 3, horizon: int = 5, fail_prob: float = 0.0,
          observe: str = "state", discount: float = 1.0) -> TabularModel:
    """The notes' 5-state chain: states 1..5, actions L/R moving one step, saturating.

    Cost 1 per step, except L from state 1, which costs 0. ``start_state`` is
    1-based (the notes' trajectories start at 3). With ``fail_prob`` an action
    does nothing with that probability. ``observe="lr"`` gives the notes'
    partially observable version: o in {l, r} with P(l | state) = 1, .75, .5, .25, 0.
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


class SigmoidPolicy:
    """P(R | o) = sigmoid(theta_k), L otherwise; k = 0 (shared) or k = o (per observation).

    The action scores (d/dtheta log pi): R: 1 - sigmoid(theta_k), L: -sigmoid(theta_k),
    in component k; 0 in the others.
    """

    def __init__(self, theta, per_observation: bool = False):
        self.theta = np.atleast_1d(np.asarray(theta, float))
        self.per_observation = per_observation

    @property
    def n_params(self) -> int:
        return len(self.theta)

    def _k(self, o):
        return np.asarray(o) if self.per_observation else np.zeros_like(np.asarray(o))

    def probs(self, o) -> np.ndarray:
        """pi(. | o), ``[..., 2]`` (L, R)."""
        p = 1.0 / (1.0 + np.exp(-self.theta[self._k(o)]))
        return np.stack([1.0 - p, p], -1)

    def score(self, o, a) -> np.ndarray:
        """g_theta(a, o), ``[..., n_params]``."""
        k = self._k(o)
        p = 1.0 / (1.0 + np.exp(-self.theta[k]))
        g = np.where(np.asarray(a) == R, 1.0 - p, -p)
        return g[..., None] * np.eye(self.n_params)[k]

    def with_theta(self, theta) -> SigmoidPolicy:
        return SigmoidPolicy(theta, self.per_observation)


# -- exact evaluation by enumeration -------------------------------------------
def enumerate_trajectories(model: TabularModel, policy):
    """Yield (P(tau), observations, actions, costs) for every tau with P(tau) > 0.

    observations, actions, costs: tuples of length H.
    """
    H = model.horizon

    def walk(h, s, prob, obs, acts, costs):
        if h == H:
            yield prob, obs, acts, costs
            return
        for o in np.flatnonzero(model.O[s]):
            pi = policy.probs(o)
            for a in np.flatnonzero(pi):
                for s2 in np.flatnonzero(model.T[a, s]):
                    p = prob * model.O[s, o] * pi[a] * model.T[a, s, s2]
                    yield from walk(h + 1, s2, p, obs + (int(o),), acts + (int(a),),
                                    costs + (model.c[a, s],))

    for s in np.flatnonzero(model.start):
        yield from walk(0, s, model.start[s], (), (), ())


def exact_expectation(model: TabularModel, policy, f) -> np.ndarray:
    """sum_tau P(tau) f(observations, actions, costs), by enumeration."""
    return sum(p * np.asarray(f(o, a, c), float)
               for p, o, a, c in enumerate_trajectories(model, policy))


def _discounted(costs, gamma):
    return float(np.sum(np.asarray(costs) * gamma ** np.arange(len(costs))))


def exact_J(model: TabularModel, policy) -> float:
    """J(theta) = E[sum_h gamma^(h-1) c_h]."""
    return float(exact_expectation(model, policy,
                                   lambda o, a, c: _discounted(c, model.discount)))


def exact_gradient(model: TabularModel, policy) -> np.ndarray:
    """dJ/dtheta = sum_tau P(tau) c_gamma(tau) sum_h g(a_h, o_h), ``[n_params]``."""
    def f(o, a, c):
        return _discounted(c, model.discount) * policy.score(np.array(o), np.array(a)).sum(0)

    return exact_expectation(model, policy, f)


def exact_heuristic_gradient(model: TabularModel, policy) -> np.ndarray:
    """E[sum_h (sum_{j>=h} gamma^(j-h) c_j) g_h]: the expectation of the "step" heuristic."""
    gamma = model.discount

    def f(o, a, c):
        scores = policy.score(np.array(o), np.array(a))
        ctg = [_discounted(c[h:], gamma) for h in range(len(c))]
        return (np.asarray(ctg)[:, None] * scores).sum(0)

    return exact_expectation(model, policy, f)


def dp_values(model: TabularModel, policy) -> tuple[np.ndarray, np.ndarray]:
    """Exact Q_h(s, a) ``[H, S, A]`` and V_h(s) ``[H+1, S]`` (fully observable, memoryless).

    Q_h(s, a) = c_a(s) + gamma sum_j T_a[s, j] V_{h+1}(j),  V_h(s) = sum_a pi(a|s) Q_h(s, a),
    V_H = 0. These are the step-discounted values (the cost-to-go from h).
    """
    H, S, A = model.horizon, model.n_states, model.n_actions
    pi = policy.probs(np.arange(S))  # [S, A]; the observation is the state
    Q, V = np.zeros((H, S, A)), np.zeros((H + 1, S))
    for h in reversed(range(H)):
        Q[h] = model.c.T + model.discount * np.einsum("asj,j->sa", model.T, V[h + 1])
        V[h] = (pi * Q[h]).sum(1)
    return Q, V


def dp_gradient(model: TabularModel, policy) -> np.ndarray:
    """The third form with the exact Q, by dynamic programming instead of enumeration:

        dJ/dtheta = sum_h gamma^(h-1) sum_s d_h(s) sum_a pi(a|s) g(a, s) Q_h(s, a)

    with d_h the state distribution at step h. Fully observable models only.
    """
    if not np.allclose(model.O, np.eye(model.n_states)):
        raise ValueError("dp_gradient needs a fully observable model")
    Q, _ = dp_values(model, policy)
    S, A = model.n_states, model.n_actions
    s_idx = np.repeat(np.arange(S), A)
    a_idx = np.tile(np.arange(A), S)
    pi = policy.probs(np.arange(S))
    g = policy.score(s_idx, a_idx).reshape(S, A, -1)
    d, grad = model.start.copy(), np.zeros(policy.n_params)
    for h in range(model.horizon):
        grad += model.discount ** h * np.einsum("s,sa,sap,sa->p", d, pi, g, Q[h])
        d = np.einsum("s,sa,asj->j", d, pi, model.T)
    return grad


# -- Monte-Carlo batches ---------------------------------------------------------
@dataclass
class TabularBatch:
    """N sampled episodes, time-major, in the same shape as a rollout's Trajectories.

    obs: one-hot observation features ``[H, N, K]`` (for the baselines);
    observation, state, act: indices ``[H, N]``; cost, mask ``[H, N]``;
    scores: g_theta(a_h, o_h) ``[H, N, P]``; terminated ``[N]`` (never, here).
    """

    obs: torch.Tensor
    observation: np.ndarray
    state: np.ndarray
    act: np.ndarray
    cost: torch.Tensor
    mask: torch.Tensor
    scores: torch.Tensor
    terminated: torch.Tensor


def _categorical(p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    u = rng.random(p.shape[0])
    return np.minimum((np.cumsum(p, 1) < u[:, None]).sum(1), p.shape[1] - 1)


def make_batch(model: TabularModel, policy, observation, state, act) -> TabularBatch:
    """A TabularBatch from index arrays ``[H, N]`` (e.g. a trajectory from the notes)."""
    observation, state, act = (np.asarray(x, int) for x in (observation, state, act))
    H, N = act.shape
    cost = model.c[act, state]
    return TabularBatch(
        obs=torch.from_numpy(np.eye(model.n_obs)[observation]).float(),
        observation=observation, state=state, act=act,
        cost=torch.from_numpy(cost).double(), mask=torch.ones(H, N, dtype=torch.float64),
        scores=torch.from_numpy(policy.score(observation, act)).double(),
        terminated=torch.zeros(N, dtype=torch.bool),
    )


def sample(model: TabularModel, policy, n: int, rng: np.random.Generator) -> TabularBatch:
    """Draw n episodes of H steps, vectorized over episodes."""
    H = model.horizon
    state = np.zeros((H, n), int)
    observation, act = np.zeros_like(state), np.zeros_like(state)
    s = _categorical(np.broadcast_to(model.start, (n, model.n_states)), rng)
    for h in range(H):
        o = _categorical(model.O[s], rng)
        a = _categorical(policy.probs(o), rng)
        state[h], observation[h], act[h] = s, o, a
        s = _categorical(model.T[a, s], rng)
    return make_batch(model, policy, observation, state, act)


# -- belief states ----------------------------------------------------------------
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
