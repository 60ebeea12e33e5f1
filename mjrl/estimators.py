"""Cost-to-go, baselines and advantages.

Notation follows the notes: c_h is the cost at step h, gamma the discount.
Arrays are time-major ``[H, N]``; ``mask`` is 1 on steps inside the episode.

cost-to-go (discounting from the current step, the common heuristic):

    C_h = sum_{j >= h} gamma^(j - h) c_j  (+ gamma^(H - h) V(o_H) at truncation)

advantage:

    A_h = C_h - b(o_h, h)
"""

from __future__ import annotations

import numpy as np
import scipy.signal
import torch
from torch import nn

from mjrl.policies import ACTIVATIONS


def discounted_cumsum(x: torch.Tensor, discount: float) -> torch.Tensor:
    """y_h = sum_{j >= h} discount^(j - h) x_j along axis 0 (time), vectorized."""
    arr = x.detach().double().numpy()[::-1]
    y = scipy.signal.lfilter([1.0], [1.0, -float(discount)], arr, axis=0)[::-1]
    return torch.from_numpy(np.array(y, order="C")).to(x.dtype)  # a copy: no negative strides


def cost_to_go(cost: torch.Tensor, mask: torch.Tensor, discount: float,
               bootstrap: torch.Tensor | None = None) -> torch.Tensor:
    """C_h = sum_{j >= h} gamma^(j-h) mask_j c_j, ``[H, N]``.

    ``bootstrap`` (``[N]``), if given, is a value estimate of the state after
    the last step, added as gamma^(H-h) V for episodes still running at H
    (truncated, not terminated); terminated episodes get nothing after the end.
    """
    c = cost * mask
    if bootstrap is not None:
        H = c.shape[0]
        tail = torch.zeros_like(c[:1])
        tail[0] = bootstrap * mask[-1]
        c = torch.cat([c, tail], 0)
        return discounted_cumsum(c, discount)[:H] * mask
    return discounted_cumsum(c, discount) * mask


def explained_variance(prediction: torch.Tensor, target: torch.Tensor,
                       mask: torch.Tensor) -> float:
    """1 - Var[target - prediction] / Var[target] over the unmasked steps."""
    m = mask.bool()
    t, p = target[m], prediction[m]
    var = t.var()
    return float("nan") if var <= 0 else float(1.0 - (t - p).var() / var)


class MLPBaseline(nn.Module):
    """b(o_h, h): an MLP value function fit by regression on the cost-to-go.

    Inputs are the normalized observation and the time fraction h / H (the
    cost-to-go of a finite-horizon task depends on the time left).
    Targets are standardized before fitting; predictions are mapped back.
    """

    def __init__(self, obs_dim: int, hidden: tuple[int, ...] = (64, 64), lr: float = 1e-3,
                 epochs: int = 5, minibatch: int = 1024, activation: str = "tanh"):
        super().__init__()
        layers: list[nn.Module] = []
        width = obs_dim + 1
        for h in hidden:
            layers += [nn.Linear(width, h), ACTIVATIONS[activation]()]
            width = h
        layers.append(nn.Linear(width, 1))
        self.net = nn.Sequential(*layers)
        self.register_buffer("target_mean", torch.zeros(()))
        self.register_buffer("target_std", torch.ones(()))
        self.epochs, self.minibatch = epochs, minibatch
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=lr)

    @staticmethod
    def features(obs: torch.Tensor) -> torch.Tensor:
        H = obs.shape[0]
        t = (torch.arange(H, dtype=obs.dtype) / H).view(H, *([1] * (obs.dim() - 1)))
        return torch.cat([obs, t.expand(*obs.shape[:-1], 1)], -1)

    @torch.no_grad()
    def predict(self, obs: torch.Tensor) -> torch.Tensor:
        """Baseline values ``[H, N]`` for observations ``[H, N, obs_dim]``."""
        out = self.net(self.features(obs)).squeeze(-1)
        return out * self.target_std + self.target_mean

    def fit(self, obs: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor,
            generator: torch.Generator | None = None) -> float:
        """Regress on ``targets`` ``[H, N]`` at unmasked steps; returns the final MSE."""
        m = mask.bool()
        x = self.features(obs)[m]
        y = targets[m]
        if len(y) == 0:
            return float("nan")
        self.target_mean.fill_(y.mean())
        self.target_std.fill_(y.std().clamp_min(1e-6) if len(y) > 1 else 1.0)
        y = (y - self.target_mean) / self.target_std
        loss = torch.zeros(())
        for _ in range(self.epochs):
            perm = torch.randperm(len(y), generator=generator)
            for i in range(0, len(y), self.minibatch):
                idx = perm[i:i + self.minibatch]
                loss = (self.net(x[idx]).squeeze(-1) - y[idx]).pow(2).mean()
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
        return loss.item()


def normalize(adv: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Standardize advantages over the unmasked steps (masked steps stay 0)."""
    m = mask.bool()
    if m.sum() < 2:
        return adv * mask
    v = adv[m]
    return (adv - v.mean()) / (v.std() + 1e-8) * mask
