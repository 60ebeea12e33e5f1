"""Monte-Carlo batches of a tabular model, and their `Trajectories` for the trainer's
functions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mjrl.tabular.models import TabularModel
from mjrl.tabular.policies import (
    acts_on_belief,
)


@dataclass
class TabularBatch:
    """N sampled episodes, time-major, in the same shape as a rollout's Trajectories.

    obs: what the policy acted on, as features ``[H, N, K]``: the one-hot
    observation, or the belief for a belief-state policy (the baselines see it
    too); final_obs: the same after the last step ``[N, K]``.
    observation, state, act: indices ``[H, N]`` (act: the move);
    sampled_act: the action as the policy sampled it ``[H, N, act_dim]`` (the
    move's index, or the Gaussian action u of `GaussianThresholdPolicy`);
    inputs: the policy's inputs x_h as its `probs` takes them (observation
    indices ``[H, N]``, or beliefs ``[H, N, S]``);
    cost, mask ``[H, N]`` (cost 0 where masked); scores: g_theta(a_h, x_h)
    ``[H, N, P]`` (0 where masked); terminated ``[N]``: entered a terminal state.
    """

    obs: torch.Tensor
    observation: np.ndarray
    state: np.ndarray
    act: np.ndarray
    cost: torch.Tensor
    mask: torch.Tensor
    scores: torch.Tensor
    terminated: torch.Tensor
    sampled_act: torch.Tensor | None = None
    final_obs: torch.Tensor | None = None
    inputs: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.cost.shape[1]

    def episodes(self, lo: int, hi: int) -> TabularBatch:
        """Episodes lo..hi-1 as a batch of their own."""
        cols = slice(lo, hi)
        return TabularBatch(
            obs=self.obs[:, cols], observation=self.observation[:, cols],
            state=self.state[:, cols], act=self.act[:, cols], cost=self.cost[:, cols],
            mask=self.mask[:, cols], scores=self.scores[:, cols],
            terminated=self.terminated[cols],
            sampled_act=None if self.sampled_act is None else self.sampled_act[:, cols],
            final_obs=None if self.final_obs is None else self.final_obs[cols],
            inputs=None if self.inputs is None else self.inputs[:, cols])


def _categorical(p: np.ndarray, rng: np.random.Generator, cumulative: bool = False) -> np.ndarray:
    """One index per row of ``p`` ``[n, k]`` (or of its cumulative sums, if ``cumulative``)."""
    u = rng.random(p.shape[0])
    c = p if cumulative else np.cumsum(p, 1)
    return np.minimum((c < u[:, None]).sum(1), p.shape[1] - 1)


def make_batch(model: TabularModel, policy, observation, state, act) -> TabularBatch:
    """A TabularBatch from index arrays ``[H, N]`` (e.g. a trajectory written by hand).

    Every step is inside the episode; the policy acts on the observation.
    """
    observation, state, act = (np.asarray(x, int) for x in (observation, state, act))
    H, N = act.shape
    cost = model.c[act, state]
    return TabularBatch(
        obs=torch.from_numpy(np.eye(model.n_obs)[observation]).float(),
        observation=observation, state=state, act=act,
        cost=torch.from_numpy(cost).double(), mask=torch.ones(H, N, dtype=torch.float64),
        scores=torch.from_numpy(policy.score(observation, act)).double(),
        terminated=torch.zeros(N, dtype=torch.bool),
        sampled_act=torch.from_numpy(act[..., None].astype(np.float32)),
        inputs=observation,
    )


def sample(model: TabularModel, policy, n: int, rng: np.random.Generator) -> TabularBatch:
    """Draw n episodes of up to H steps, vectorized over episodes.

    A belief-state policy acts on the exact belief, filtered along each episode
    from its observations and moves (`belief_update`, `belief_predict`).
    """
    H, S, A = model.horizon, model.n_states, model.n_actions
    on_belief = acts_on_belief(policy)
    K = S if on_belief else model.n_obs
    if not on_belief:  # a policy of the observation index: pi and g tabulated once
        o_all = np.arange(K)
        pi_table = np.cumsum(policy.probs(o_all), 1)
        score_table = policy.score(o_all[:, None], np.arange(A)[None])  # [K, A, P]
    T_cum, O_cum = np.cumsum(model.T, -1), np.cumsum(model.O, -1)
    state = np.zeros((H, n), int)
    observation, act = np.zeros_like(state), np.zeros_like(state)
    inputs = np.zeros((H, n, K), np.float32)
    raw_inputs = np.zeros((H, n, S)) if on_belief else np.zeros((H, n), int)
    sampled, scores = None, np.zeros((H, n, policy.n_params))
    alive = np.zeros((H, n), bool)
    running = np.ones(n, bool)
    prior = np.broadcast_to(model.start, (n, S))
    s = _categorical(prior, rng)

    def observe(s, prior):
        o = s if model.fully_observable else _categorical(O_cum[s], rng, cumulative=True)
        if not on_belief:
            return o, None
        post = prior * model.O[:, o].T
        return o, post / post.sum(1, keepdims=True)

    for h in range(H):
        o, b = observe(s, prior)
        if on_belief:
            x = b
            if hasattr(policy, "draw"):
                a, u = policy.draw(b, rng)
            else:
                a = _categorical(policy.probs(b), rng)
                u = a[:, None].astype(float)
            scores[h] = policy.score(b, a)
            inputs[h] = b
        else:
            x = o
            if hasattr(policy, "draw"):
                a, u = policy.draw(o, rng)
            else:
                a = _categorical(pi_table[o], rng, cumulative=True)
                u = a[:, None].astype(float)
            scores[h] = score_table[o, a]
            inputs[h, np.arange(n), o] = 1.0
        if sampled is None:
            sampled = np.zeros((H, n, u.shape[-1]), np.float32)
        state[h], observation[h], act[h], sampled[h], raw_inputs[h] = s, o, a, u, x
        alive[h] = running
        if on_belief:
            prior = np.einsum("ns,nsj->nj", b, model.T[a])
        s = _categorical(T_cum[a, s], rng, cumulative=True)
        running = running & ~model.terminal[s]
    o, b = observe(s, prior)
    final = b if on_belief else np.eye(K, dtype=np.float32)[o]
    mask = alive.astype(float)
    cost = model.c[act, state] * mask
    return TabularBatch(
        obs=torch.from_numpy(inputs), observation=observation, state=state, act=act,
        cost=torch.from_numpy(cost), mask=torch.from_numpy(mask),
        scores=torch.from_numpy(scores * mask[..., None]),
        terminated=torch.from_numpy(~running),
        sampled_act=torch.from_numpy(sampled),
        final_obs=torch.from_numpy(final).float(),
        inputs=raw_inputs,
    )


def trajectories(batch: TabularBatch):
    """The batch as the `mjrl.trajectories.Trajectories` a rollout returns.

    float32 obs (= raw_obs: no normalizer), act (the sampled action), cost and
    mask, time-major; terminated; nothing diverged; qpos None; time = the step index.
    """
    from mjrl.trajectories import Trajectories

    H, N = batch.cost.shape
    obs = batch.obs.float().contiguous()
    final = batch.final_obs if batch.final_obs is not None else torch.zeros_like(obs[0])
    return Trajectories(
        obs=obs, raw_obs=obs.clone(), act=batch.sampled_act.float().contiguous(),
        cost=batch.cost.float().contiguous(), mask=batch.mask.float().contiguous(),
        terminated=batch.terminated.clone(), diverged=torch.zeros(N, dtype=torch.bool),
        final_obs=final.float().contiguous(), qpos=None,
        time=np.repeat(np.arange(H + 1, dtype=float)[:, None], N, 1),
    )


