"""Exact J, dJ/dtheta, the Fisher and the mean of any estimator, by enumerating every
trajectory; the Q form by dynamic programming."""

from __future__ import annotations

import numpy as np
import torch

from mjrl.tabular.models import TabularModel
from mjrl.tabular.policies import (
    acts_on_belief,
    policy_fisher,
)
from mjrl.tabular.sampling import TabularBatch


def enumerate_batch(model: TabularModel, policy) -> tuple[np.ndarray, TabularBatch]:
    """Every trajectory with nonzero probability, as one batch of M episodes.

    Returns (P(tau) ``[M]``, the batch, time-major ``[H, M]`` as `sample` makes
    it): an exact expectation is then a P-weighted sum over the batch's
    episodes, of any function of them (e.g. `mjrl.estimators.psi` with a fixed
    baseline). Steps after a termination are masked, as in a sample. The
    batch's ``sampled_act`` is the move's index.
    """
    H, S = model.horizon, model.n_states
    on_belief = acts_on_belief(policy)
    s = np.flatnonzero(model.start)
    prob, prior = model.start[s], np.broadcast_to(model.start, (len(s), S))
    running = ~model.terminal[s]
    cols = {k: [] for k in ("state", "observation", "act", "alive", "inputs")}
    for _ in range(H):
        M = len(s)
        # Every (observation, action, next state) continuation of every path, [M, K, A, S].
        valid_o = model.O[s] > 0                                       # [M, K]
        if on_belief:
            post = prior[:, None, :] * model.O.T[None]                 # [M, K, S]
            z = post.sum(-1, keepdims=True)
            x = np.where(valid_o[..., None], post / np.where(z > 0, z, 1.0), model.start)
        else:
            x = np.broadcast_to(np.arange(model.n_obs), (M, model.n_obs))
        pi = policy.probs(x)                                           # [M, K, A]
        w = (model.O[s][:, :, None, None] * pi[..., None]
             * model.T[:, s].transpose(1, 0, 2)[:, None])              # [M, K, A, S]
        w = np.where(valid_o[..., None, None], w, 0.0)
        # A path that has ended continues once, masked, with weight 1.
        ended = np.zeros_like(w)
        ended[:, 0, 0, 0] = 1.0
        w = np.where(running[:, None, None, None], w, ended)
        m, o, a, s2 = np.nonzero(w)
        for k in cols:
            cols[k] = [v[m] for v in cols[k]]
        cols["state"].append(s[m])
        cols["observation"].append(o)
        cols["act"].append(a)
        cols["alive"].append(running[m])
        cols["inputs"].append(x[m, o])
        prob = prob[m] * w[m, o, a, s2]
        if on_belief:
            b = x[m, o]
            prior = np.einsum("ns,nsj->nj", b, model.T[a])
        keep_state = ~running[m]
        s = np.where(keep_state, s[m], s2)
        running = running[m] & ~model.terminal[s]
    state, observation, act = (np.stack(cols[k]) for k in ("state", "observation", "act"))
    mask = np.stack(cols["alive"]).astype(float)
    inputs = np.stack(cols["inputs"])
    obs = inputs if on_belief else np.eye(model.n_obs)[inputs]
    scores = policy.score(inputs, act) * mask[..., None]
    batch = TabularBatch(
        obs=torch.from_numpy(obs).float(), observation=observation, state=state, act=act,
        cost=torch.from_numpy(model.c[act, state] * mask), mask=torch.from_numpy(mask),
        scores=torch.from_numpy(scores), terminated=torch.from_numpy(~running),
        sampled_act=torch.from_numpy(act[..., None].astype(np.float32)),
        inputs=inputs)
    return prob, batch


def enumerate_trajectories(model: TabularModel, policy):
    """Yield (P(tau), inputs, actions, costs) for every tau with P(tau) > 0.

    inputs, actions, costs: tuples with one entry per step the episode acts in
    (H, or fewer if it enters a terminal state). inputs are what the policy
    acted on: observation indices, or beliefs for a belief-state policy.
    """
    prob, batch = enumerate_batch(model, policy)
    lengths = batch.mask.sum(0).numpy().astype(int)
    cost = batch.cost.numpy()
    for n in range(len(prob)):
        k = lengths[n]
        inputs = tuple(batch.inputs[:k, n] if acts_on_belief(policy)
                       else batch.inputs[:k, n].tolist())
        yield (prob[n], inputs, tuple(batch.act[:k, n].tolist()),
               tuple(cost[:k, n].tolist()))


def exact_expectation(model: TabularModel, policy, f) -> np.ndarray:
    """sum_tau P(tau) f(inputs, actions, costs), by enumeration."""
    return sum(p * np.asarray(f(x, a, c), float)
               for p, x, a, c in enumerate_trajectories(model, policy))


def _discounts(model: TabularModel) -> np.ndarray:
    return model.discount ** np.arange(model.horizon)[:, None]


def exact_J(model: TabularModel, policy) -> float:
    """J(theta) = E[sum_h gamma^h c_h]."""
    prob, batch = enumerate_batch(model, policy)
    return float(prob @ (batch.cost.numpy() * _discounts(model)).sum(0))


def exact_gradient(model: TabularModel, policy) -> np.ndarray:
    """dJ/dtheta = sum_tau P(tau) c_gamma(tau) sum_h g(a_h, x_h), ``[n_params]``."""
    prob, batch = enumerate_batch(model, policy)
    total = (batch.cost.numpy() * _discounts(model)).sum(0)
    return np.einsum("n,n,np->p", prob, total, batch.scores.numpy().sum(0))


def exact_heuristic_gradient(model: TabularModel, policy) -> np.ndarray:
    """E[sum_h (sum_{j>=h} gamma^(j-h) c_j) g_h]: the expectation of the "step" convention.

    Not the gradient of any objective for gamma < 1 (it weighs late steps as
    much as early ones); for gamma = 1 it is dJ/dtheta.
    """
    prob, batch = enumerate_batch(model, policy)
    cost, ctg = batch.cost.numpy(), np.zeros(batch.cost.shape)
    running = np.zeros(cost.shape[1])
    for h in reversed(range(model.horizon)):
        running = cost[h] + model.discount * running
        ctg[h] = running
    return np.einsum("n,hn,hnp->p", prob, ctg, batch.scores.numpy())


def exact_fisher(model: TabularModel, policy) -> np.ndarray:
    """The policy's Fisher information averaged over the steps episodes act in,

        F = E[sum_h F(x_h)] / E[number of steps],   F(x) = the policy's `fisher`,

    which the mean over a batch's unmasked steps (npg's Fisher) estimates. ``[P, P]``.
    """
    prob, batch = enumerate_batch(model, policy)
    weight = prob * batch.mask.numpy()  # [H, M]
    P, total = policy.n_params, np.zeros((policy.n_params, policy.n_params))
    for h in range(model.horizon):
        for lo in range(0, len(prob), 4096):  # in chunks: [chunk, P, P] at a time
            x = batch.inputs[h, lo:lo + 4096]
            total += np.einsum("n,npq->pq", weight[h, lo:lo + 4096], policy_fisher(policy, x))
    return total.reshape(P, P) / weight.sum()


def expected_estimate(model: TabularModel, policy, psi_of) -> np.ndarray:
    """E[sum_h Psi_h g_h], the mean of an estimator with weights Psi, by enumeration.

    ``psi_of(batch)`` returns Psi ``[H, M]`` for the enumerated `TabularBatch`
    (e.g. `mjrl.estimators.psi` with a baseline fixed in advance); Psi of an
    episode must depend on that episode alone.
    """
    prob, batch = enumerate_batch(model, policy)
    w = np.asarray(psi_of(batch), float) * batch.mask.numpy()
    return np.einsum("n,hn,hnp->p", prob, w, batch.scores.numpy())


def dp_values(model: TabularModel, policy) -> tuple[np.ndarray, np.ndarray]:
    """Exact Q_h(s, a) ``[H, S, A]`` and V_h(s) ``[H+1, S]`` (fully observable, memoryless).

    Q_h(s, a) = c_a(s) + gamma sum_j T_a[s, j] V_{h+1}(j),  V_h(s) = sum_a pi(a|s) Q_h(s, a),
    V_H = 0 and V = Q = 0 in terminal states. These are the step-discounted
    values (the expected cost-to-go from h).
    """
    H, S, A = model.horizon, model.n_states, model.n_actions
    pi = policy.probs(np.arange(S))  # [S, A]; the observation is the state
    alive = ~model.terminal
    Q, V = np.zeros((H, S, A)), np.zeros((H + 1, S))
    for h in reversed(range(H)):
        Q[h] = (model.c.T + model.discount * np.einsum("asj,j->sa", model.T, V[h + 1]))
        Q[h] *= alive[:, None]
        V[h] = (pi * Q[h]).sum(1)
    return Q, V


def q_form_gradient(model: TabularModel, policy) -> np.ndarray:
    """The third form of the policy-gradient theorem with the exact Q:

        dJ/dtheta = sum_h gamma^h sum_s d_h(s) sum_a pi(a|s) g(a, s) Q_h(s, a)

    with d_h the distribution of the (not yet terminated) state at step h. It
    sums over every action, so it needs Q(s, a) for actions that were not
    taken: exact here, where dynamic programming gives Q; not a sample
    estimator. Fully observable models and memoryless policies only.
    """
    if not model.fully_observable:
        raise ValueError("q_form_gradient needs a fully observable model")
    if acts_on_belief(policy):
        raise ValueError("q_form_gradient needs a memoryless policy")
    Q, _ = dp_values(model, policy)
    S, A = model.n_states, model.n_actions
    s_idx = np.repeat(np.arange(S), A)
    a_idx = np.tile(np.arange(A), S)
    pi = policy.probs(np.arange(S))
    g = policy.score(s_idx, a_idx).reshape(S, A, -1)
    alive = ~model.terminal
    d, grad = model.start * alive, np.zeros(policy.n_params)
    for h in range(model.horizon):
        grad += model.discount ** h * np.einsum("s,sa,sap,sa->p", d, pi, g, Q[h])
        d = np.einsum("s,sa,asj->j", d, pi, model.T) * alive
    return grad


