"""Baselines b(tau_h): estimates of the cost-to-go C_h = sum_{j>=h} gamma^(j-h) c_j.

Interface: ``fit(traj)`` regresses on traj's cost-to-go (or on ``targets``);
``predict(traj)`` returns b ``[H, N]``. ``traj`` is anything with time-major
``obs`` [H, N, obs_dim], ``cost`` and ``mask`` [H, N] (a rollout's
`Trajectories` or a tabular batch). Each is an ``nn.Module``, so it
checkpoints. The advantage estimator (`mjrl.estimators.psi`) subtracts b.
"""

from __future__ import annotations

import torch
from torch import nn

from mjrl.estimators import cost_to_go
from mjrl.policies import ACTIVATIONS

BASELINES = ("none", "time-mean", "linear", "mlp")


class Baseline(nn.Module):
    def __init__(self, discount: float):
        super().__init__()
        self.discount = float(discount)

    def targets(self, traj, bootstrap: torch.Tensor | None = None,
                truncated: torch.Tensor | None = None) -> torch.Tensor:
        """The regression targets: traj's cost-to-go, with ``bootstrap`` owed after
        the ``truncated`` episodes (`mjrl.estimators.cost_to_go`)."""
        return cost_to_go(traj.cost, traj.mask, self.discount, bootstrap,
                          getattr(traj, "terminated", None), truncated)

    def final_values(self, traj) -> torch.Tensor:
        """b at the state after each episode's last step: (final_obs, step L), ``[N]``,
        L the episode's length (the value owed after a cut, `mjrl.slots`)."""
        steps = traj.mask.sum(0).round().long()
        return self.predict_rows(traj.final_obs, steps, traj.cost.shape[0]).to(traj.cost.dtype)

    def predict_rows(self, obs: torch.Tensor, steps: torch.Tensor, rows: int) -> torch.Tensor:
        """b(o, h) for flat rows ``obs`` ``[n, obs_dim]`` at steps ``steps`` ``[n]`` of a
        batch of ``rows`` time steps (what `predict` gives at those rows), ``[n]``."""
        raise NotImplementedError


class NoBaseline(Baseline):
    """b = 0."""

    def predict(self, traj) -> torch.Tensor:
        return torch.zeros_like(traj.cost)

    def predict_rows(self, obs, steps, rows):
        return torch.zeros(len(obs), dtype=obs.dtype)

    def fit(self, traj, targets: torch.Tensor | None = None) -> float:
        return float("nan")


class TimeMeanBaseline(Baseline):
    """b_h = mean over episodes of C_h at unmasked steps (0 where none), ``[horizon]``."""

    def __init__(self, horizon: int, discount: float):
        super().__init__(discount)
        self.register_buffer("values", torch.zeros(int(horizon)))

    def predict(self, traj) -> torch.Tensor:
        H = traj.cost.shape[0]
        v = torch.zeros(H, dtype=traj.cost.dtype)
        k = min(H, len(self.values))
        v[:k] = self.values[:k]
        return v.view(H, *[1] * (traj.cost.dim() - 1)).expand_as(traj.cost).clone()

    def predict_rows(self, obs, steps, rows):
        k = min(rows, len(self.values))
        inside = steps < k
        out = torch.zeros(len(obs), dtype=self.values.dtype)
        out[inside] = self.values[steps[inside]]
        return out

    def fit(self, traj, targets: torch.Tensor | None = None) -> float:
        y = self.targets(traj) if targets is None else targets
        m = traj.mask
        count = m.sum(1)
        mean = (y * m).sum(1) / count.clamp_min(1)
        k = min(len(mean), len(self.values))
        self.values.zero_()
        self.values[:k] = mean[:k].to(self.values.dtype)
        return float((((self.predict(traj) - y) * m) ** 2).sum() / m.sum().clamp_min(1))


class LinearBaseline(Baseline):
    """b(o_h, h) = w . phi(o_h, h), phi = (o, o^2, t, t^2, t^3, 1) with t = h / horizon.

    Fit by ridge least squares over the unmasked steps:
        w = (X^T X / n + reg I)^-1 X^T y / n    (in float64)
    """

    def __init__(self, obs_dim: int, horizon: int, discount: float, reg: float = 1e-5):
        super().__init__(discount)
        self.horizon, self.reg = int(horizon), float(reg)
        self.register_buffer("weight", torch.zeros(2 * obs_dim + 4, dtype=torch.float64))

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        H = obs.shape[0]
        t = (torch.arange(H, dtype=torch.float64) / self.horizon).view(
            H, *[1] * (obs.dim() - 1)).expand(*obs.shape[:-1], 1)
        o = obs.double()
        return torch.cat([o, o * o, t, t * t, t ** 3, torch.ones_like(t)], -1)

    def predict(self, traj) -> torch.Tensor:
        return (self.features(traj.obs) @ self.weight).to(traj.cost.dtype)

    def predict_rows(self, obs, steps, rows):
        t = (steps.to(torch.float64) / self.horizon).unsqueeze(-1)
        o = obs.double()
        return torch.cat([o, o * o, t, t * t, t ** 3, torch.ones_like(t)], -1) @ self.weight

    def fit(self, traj, targets: torch.Tensor | None = None) -> float:
        y = (self.targets(traj) if targets is None else targets).double()
        m = traj.mask.bool()
        X, y = self.features(traj.obs)[m], y[m]
        if len(y) == 0:
            return float("nan")
        n = len(y)
        A = X.T @ X / n + self.reg * torch.eye(X.shape[1], dtype=torch.float64)
        self.weight.copy_(torch.linalg.solve(A, X.T @ y / n))
        return float(((X @ self.weight - y) ** 2).mean())


class MLPBaseline(Baseline):
    """b(o_h, h): an MLP value function fit by regression on the cost-to-go.

    Inputs are the normalized observation and the time fraction h / H (the
    cost-to-go of a finite-horizon task depends on the time left).
    Targets are standardized before fitting; predictions are mapped back.
    """

    def __init__(self, obs_dim: int, hidden: tuple[int, ...] = (64, 64), lr: float = 1e-3,
                 epochs: int = 5, minibatch: int = 1024, activation: str = "tanh",
                 discount: float = 1.0, generator: torch.Generator | None = None):
        super().__init__(discount)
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
        self.generator = generator

    @staticmethod
    def features(obs: torch.Tensor) -> torch.Tensor:
        H = obs.shape[0]
        t = (torch.arange(H, dtype=obs.dtype) / H).view(H, *([1] * (obs.dim() - 1)))
        return torch.cat([obs, t.expand(*obs.shape[:-1], 1)], -1)

    @torch.no_grad()
    def predict(self, traj) -> torch.Tensor:
        """Baseline values ``[H, N]`` for observations ``[H, N, obs_dim]``; 0 at masked
        steps when the batch has any (only its unmasked steps are evaluated)."""
        running = traj.mask > 0
        if bool(running.all()):
            out = self.net(self.features(traj.obs)).squeeze(-1)
            return out * self.target_std + self.target_mean
        H = running.shape[0]
        steps = torch.arange(H).view(H, *[1] * (running.dim() - 1)).expand(running.shape)
        values = torch.zeros(running.shape, dtype=traj.obs.dtype)
        values[running] = self.predict_rows(traj.obs[running], steps[running], H)
        return values

    @torch.no_grad()
    def predict_rows(self, obs, steps, rows):
        t = steps.to(obs.dtype) / rows  # the time feature of row h of `features`
        out = self.net(torch.cat([obs, t.unsqueeze(-1)], -1)).squeeze(-1)
        return out * self.target_std + self.target_mean

    def fit(self, traj, targets: torch.Tensor | None = None) -> float:
        """Regress on ``targets`` ``[H, N]`` at unmasked steps; returns the final MSE."""
        targets = self.targets(traj) if targets is None else targets
        m = traj.mask.bool()
        H = m.shape[0]
        t = (torch.arange(H, dtype=traj.obs.dtype) / H).view(H, *([1] * (m.dim() - 1)))
        x = torch.cat([traj.obs[m], t.expand(m.shape)[m].unsqueeze(-1)], -1)  # features, rows m
        y = targets[m]
        if len(y) == 0:
            return float("nan")
        self.target_mean.fill_(y.mean())
        self.target_std.fill_(y.std().clamp_min(1e-6) if len(y) > 1 else 1.0)
        y = (y - self.target_mean) / self.target_std
        loss = torch.zeros(())
        for _ in range(self.epochs):
            perm = torch.randperm(len(y), generator=self.generator)
            for i in range(0, len(y), self.minibatch):
                idx = perm[i:i + self.minibatch]
                loss = (self.net(x[idx]).squeeze(-1) - y[idx]).pow(2).mean()
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
        return loss.item()


def make_baseline(kind: str, obs_dim: int, horizon: int, discount: float, *,
                  hidden: tuple[int, ...] = (64, 64), lr: float = 1e-3, epochs: int = 5,
                  reg: float = 1e-5, generator: torch.Generator | None = None) -> Baseline:
    """Build the baseline named ``kind`` (one of `BASELINES`)."""
    if kind == "none":
        return NoBaseline(discount)
    if kind == "time-mean":
        return TimeMeanBaseline(horizon, discount)
    if kind == "linear":
        return LinearBaseline(obs_dim, horizon, discount, reg)
    if kind == "mlp":
        return MLPBaseline(obs_dim, tuple(hidden), lr, epochs, discount=discount,
                           generator=generator)
    raise ValueError(f"unknown baseline {kind!r}; choose one of {', '.join(BASELINES)}")
