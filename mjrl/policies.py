"""Gaussian policies with analytic log-probabilities.

A policy maps an observation o ``[..., obs_dim]`` to the mean mu(o) of a
diagonal Gaussian over actions, with log standard deviations log sigma:

    log pi(a | o) = sum_i [ -(a_i - mu_i)^2 / (2 sigma_i^2) - log sigma_i - log(2 pi) / 2 ]

The sampled action a is what gets scored; clipping to the actuator
``ctrlrange`` happens in the simulator, so the score d/dtheta log pi(a | o)
stays exact.
"""

from __future__ import annotations

import math

import torch
from torch import nn

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}


def gaussian_log_prob(action: torch.Tensor, mean: torch.Tensor,
                      log_std: torch.Tensor) -> torch.Tensor:
    """Diagonal Gaussian log-density summed over the last axis, written out."""
    z = (action - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - LOG_SQRT_2PI).sum(-1)


class GaussianMLP(nn.Module):
    """mu(o) = MLP(o); a state-independent, learnable log sigma.

    Args:
        obs_dim, act_dim: sizes of o and a.
        hidden: hidden layer sizes, e.g. (64, 64).
        activation: "tanh", "relu" or "elu".
        init_log_std: initial value of every log sigma_i.
        min_log_std, max_log_std: log sigma is clamped into this range.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...] = (64, 64),
                 activation: str = "tanh", init_log_std: float = -0.5,
                 min_log_std: float = -5.0, max_log_std: float = 2.0):
        super().__init__()
        layers: list[nn.Module] = []
        width = obs_dim
        for h in hidden:
            layers += [nn.Linear(width, h), ACTIVATIONS[activation]()]
            width = h
        out = nn.Linear(width, act_dim)
        # A small last layer starts the policy near mu = 0, which keeps early
        # exploration governed by sigma rather than by a random mean.
        nn.init.uniform_(out.weight, -1e-3, 1e-3)
        nn.init.zeros_(out.bias)
        layers.append(out)
        self.mean_net = nn.Sequential(*layers)
        self.log_std_param = nn.Parameter(torch.full((act_dim,), float(init_log_std)))
        self.min_log_std, self.max_log_std = float(min_log_std), float(max_log_std)
        self.obs_dim, self.act_dim = obs_dim, act_dim

    @property
    def log_std(self) -> torch.Tensor:
        return self.log_std_param.clamp(self.min_log_std, self.max_log_std)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The mean action mu(o), ``[..., act_dim]``."""
        return self.mean_net(obs)

    def log_prob(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """log pi(a | o), ``[...]``."""
        return gaussian_log_prob(action, self(obs), self.log_std)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None,
            deterministic: bool = False, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Sample a = mu(o) + sigma eps, or return mu(o) when ``deterministic``.

        eps ~ N(0, I) is ``noise`` when given, else drawn from ``generator``.
        """
        mean = self(obs)
        if deterministic:
            return mean
        if noise is None:
            noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return mean + torch.exp(self.log_std) * noise
