"""The trainer's update path run on tabular batches: the gradients training applies."""

from __future__ import annotations

import numpy as np
import torch

from mjrl.tabular.exact import (
    dp_values,
)
from mjrl.tabular.models import TabularModel
from mjrl.tabular.sampling import sample, trajectories


class ValueBaseline:
    """b(s_h, h) = V_h(s_h), the exact step-discounted value from `dp_values`, for a
    fully observable model (the one-hot observation picks the state); fit does nothing.
    The interface of `mjrl.estimators` baselines (predict, fit, targets)."""

    def __init__(self, model: TabularModel, policy):
        if not model.fully_observable:
            raise ValueError("ValueBaseline needs a fully observable model")
        self.values = torch.from_numpy(dp_values(model, policy)[1])  # [H + 1, S]
        self.discount = model.discount

    def predict(self, traj) -> torch.Tensor:
        H = traj.cost.shape[0]
        return torch.einsum("hnk,hk->hn", traj.obs.double(), self.values[:H]).to(traj.cost.dtype)

    def targets(self, traj) -> None:
        return None

    def fit(self, traj, targets=None) -> float:
        return float("nan")


def trajectory_batches(model: TabularModel, policy, n: int, count: int,
                       rng: np.random.Generator):
    """``count`` batches of n episodes, each as `trajectories` (sampled in chunks of
    about 50000 episodes: the sampler is vectorized over episodes)."""
    per_chunk = max(1, 50_000 // n)
    for first in range(0, count, per_chunk):
        k = min(per_chunk, count - first)
        chunk = sample(model, policy, n * k, rng)
        for i in range(k):
            yield trajectories(chunk.episodes(i * n, (i + 1) * n))


def training_gradients(model: TabularModel, policy, episodes: int, batches: int,
                       rng: np.random.Generator, estimator: str = "advantage",
                       baseline: str = "time-mean", gae_lambda: float = 1.0,
                       normalized: bool = False, conventions=("start", "step"),
                       seed: int = 0) -> dict:
    """The gradients `mjrl.train.iteration_step` applies, batch by batch.

    For each of ``batches`` batches of episodes // batches episodes, in the
    trainer's order: the baseline's prediction, `mjrl.estimators.psi` (then
    `normalize` if ``normalized``, the trainer's normalize_advantages), then
    `mjrl.reinforce.update` with an SGD step of lr = 1 on ``policy.module()``,
    whose step is minus the gradient (theta is restored after each), and then the
    baseline's fit, which the next batch's prediction uses. One baseline serves
    both conventions (it regresses on the cost-to-go, whichever convention).

    ``baseline``: a name of `mjrl.estimators.BASELINES`, or "value" (`ValueBaseline`).
    Returns {discount_from: gradients ``[batches, P]``, ("psi_std", discount_from):
    the standard deviation of the unnormalized Psi over each batch's steps ``[batches]``}.
    """
    from torch.nn.utils import parameters_to_vector, vector_to_parameters

    from mjrl.baselines import make_baseline
    from mjrl.estimators import normalize, psi
    from mjrl.reinforce import make_optimizer, update

    module = policy.module()
    params = list(module.parameters())
    theta0 = parameters_to_vector(params).detach().clone()
    optimizer = make_optimizer("sgd", params, 1.0)
    base = None
    out = {key: [] for df in conventions for key in (df, ("psi_std", df))}
    for traj in trajectory_batches(model, policy, episodes // batches, batches, rng):
        if base is None:
            base = (ValueBaseline(model, policy) if baseline == "value" else make_baseline(
                baseline, traj.obs.shape[-1], model.horizon, model.discount,
                generator=torch.Generator().manual_seed(seed)))
        b = base.predict(traj)
        for df in conventions:
            weights = psi(traj.cost, traj.mask, model.discount, estimator, df, b,
                          gae_lambda, None, traj.terminated)
            out["psi_std", df].append(float(weights[traj.mask.bool()].std()))
            if normalized:
                weights = normalize(weights, traj.mask)
            stats = update(module, optimizer, traj, weights)
            step = parameters_to_vector(params).detach() - theta0
            if stats["skipped"]:
                raise RuntimeError(f"update skipped a batch: {stats}")
            if not np.isclose(stats["grad_norm"], float(step.norm()), rtol=1e-4, atol=1e-6):
                raise RuntimeError("update's step is not lr times the gradient it reports")
            out[df].append((-step).double().numpy())
            with torch.no_grad():  # a copy: vector_to_parameters makes views of its input
                vector_to_parameters(theta0.clone(), params)
        base.fit(traj, base.targets(traj))
    return {k: np.array(v) for k, v in out.items()}


