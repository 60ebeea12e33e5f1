"""The open-loop policy: one learnable mean action per time step."""

from __future__ import annotations

import torch
from torch import nn

from mjrl.policies.gaussian import GaussianPolicy, gaussian_score, steps_like


class OpenLoopGaussian(GaussianPolicy):
    """Open loop: mu_h = m_h, one learnable mean action per time step; observations ignored.

    The mean table ``mean_table`` is ``[H, act_dim]``; steps at or past H
    use the last row. The log sigma is state-independent.
    """

    sequential = True
    rowwise = True

    def __init__(self, obs_dim: int, act_dim: int, horizon: int, init_log_std: float = -0.5,
                 min_log_std: float = -5.0, max_log_std: float = 2.0):
        super().__init__()
        self.horizon, self.obs_dim = int(horizon), obs_dim
        self.mean_table = nn.Parameter(torch.zeros(self.horizon, act_dim))
        self._init_head(0, act_dim, init_log_std, min_log_std, max_log_std, False)

    def _rows(self, steps: torch.Tensor) -> torch.Tensor:
        return self.mean_table[steps.clamp(max=self.horizon - 1)]

    def distribution(self, obs, steps=None):
        mean = self._rows(steps_like(obs) if steps is None else steps)
        return mean, self.log_std.expand(mean.shape)

    @torch.no_grad()
    def step(self, obs, h, memory, generator=None, deterministic=False, noise=None):
        mean = self._rows(torch.full(obs.shape[:-1], h, dtype=torch.long))
        return self._sample(mean, self.log_std, generator, deterministic, noise), memory

    def score(self, obs, action):
        """d log pi / d m_k = [h == k] (a - m_h) / sigma^2; d / d log sigma as usual."""
        with torch.no_grad():
            steps = steps_like(obs)
            mean, log_std = self.distribution(obs)
            s_mu, s_ls = gaussian_score(action, mean, log_std)
            raw = self.log_std_param
            inside = ((raw >= self.min_log_std) & (raw <= self.max_log_std)).to(s_ls.dtype)
            onehot = nn.functional.one_hot(steps.clamp(max=self.horizon - 1), self.horizon)
            table = onehot.to(s_mu.dtype).unsqueeze(-1) * s_mu.unsqueeze(-2)
            return {"mean_table": table, "log_std_param": s_ls * inside}
