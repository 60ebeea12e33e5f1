"""Observation normalization with running statistics.

o_norm = clip((o - mean) / sqrt(var + eps), -clip, clip), where mean and var
are running moments over every observation seen in training (Chan et al.'s
parallel update). The statistics are buffers, so they travel with the
checkpoint's ``state_dict``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class ObsNormalizer(nn.Module):
    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-8, enabled: bool = True):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.clip, self.eps, self.enabled = clip, eps, enabled

    @torch.no_grad()
    def update(self, obs: np.ndarray) -> None:
        """Fold a batch ``[M, dim]`` of raw observations into the statistics."""
        if not self.enabled or len(obs) == 0:
            return
        x = torch.as_tensor(obs, dtype=torch.float64).reshape(-1, self.mean.numel())
        n_b = float(x.shape[0])
        mean_b, var_b = x.mean(0), x.var(0, unbiased=False)
        n_a = float(self.count)
        total = n_a + n_b
        delta = mean_b - self.mean
        self.mean += delta * (n_b / total)
        m2 = self.var * n_a + var_b * n_b + delta.pow(2) * (n_a * n_b / total)
        self.var.copy_(m2 / total)
        self.count.fill_(total)

    def forward(self, obs: np.ndarray | torch.Tensor) -> torch.Tensor:
        x = torch.as_tensor(obs, dtype=torch.float64)
        if self.enabled and float(self.count) > 0:
            x = ((x - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)
        return x.float()
