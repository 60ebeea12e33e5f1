"""What every Gaussian policy shares: the density, its closed-form score, acting.

`GaussianPolicy` holds the Gaussian head (mu = W z + b on a trunk's output z;
log sigma a free vector or a second linear head on z) with its analytic score,
and sampling a = mu + sigma eps. `blocked_linear` computes a layer in fixed
blocks of `ROW_BLOCK` rows for acting (see `mjrl.policies`).
"""

from __future__ import annotations

import math

import torch
from torch import nn

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}
# The same functions those modules' forward() call, for the sampler's fast path.
ACTIVATION_FNS = {"tanh": torch.tanh, "relu": torch.relu,
                  "elu": lambda u: nn.functional.elu(u, alpha=1.0)}

def gaussian_log_prob(action: torch.Tensor, mean: torch.Tensor,
                      log_std: torch.Tensor) -> torch.Tensor:
    """Diagonal Gaussian log-density summed over the last axis, written out."""
    z = (action - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - LOG_SQRT_2PI).sum(-1)


def gaussian_score(action: torch.Tensor, mean: torch.Tensor,
                   log_std: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Closed-form (d log pi / d mu, d log pi / d log sigma), each ``[..., act_dim]``."""
    z = (action - mean) * torch.exp(-log_std)
    return z * torch.exp(-log_std), z.pow(2) - 1.0


def _activation_grad(name: str, pre: torch.Tensor, post: torch.Tensor) -> torch.Tensor:
    """f'(u) for the activation f, from its input u and output f(u)."""
    if name == "tanh":
        return 1.0 - post.pow(2)
    if name == "relu":
        return (pre > 0).to(pre.dtype)
    return torch.where(pre > 0, torch.ones_like(pre), post + 1.0)  # elu, alpha = 1


# Acting computes the layers in blocks of this many rows (`blocked_linear`); the
# sampler's lanes start at multiples of it (mjrl.sim.MIN_LANE).
ROW_BLOCK = 32


def blocked_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None,
                   block: int = ROW_BLOCK) -> torch.Tensor:
    """x W^T + b for ``x`` ``[..., in]``, one matrix product per block of ``block``
    rows (rows 0-31, 32-63, ... of x flattened over its leading axes).

    A BLAS matrix product chooses its kernel and blocking by the shape, and on some
    CPUs rounds a set of rows differently inside a larger product than alone. With
    every product of the same fixed shape, any set of whole blocks, such as a lane
    of episodes starting at a multiple of ``block``, gets bit for bit what it gets
    inside the whole batch. The cost is one product per block instead of one per
    layer, which lanes of 32 episodes make anyway (docs/performance.md).
    """
    if x.dim() != 2:
        flat = blocked_linear(x.reshape(-1, x.shape[-1]), weight, bias, block)
        return flat.reshape(*x.shape[:-1], weight.shape[0])
    if len(x) <= block:
        return nn.functional.linear(x, weight, bias)
    return torch.cat([nn.functional.linear(x[i:i + block], weight, bias)
                      for i in range(0, len(x), block)])


def _outer(delta: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Per-sample weight gradient delta x^T, ``[..., out, in]``."""
    return delta.unsqueeze(-1) * x.unsqueeze(-2)


class GaussianPolicy(nn.Module):
    """What every Gaussian policy shares: log-std handling, sampling, log pi, score.

    Subclasses implement ``_features(obs)`` -> (trunk output z ``[..., width]``,
    a cache for the score) and ``_trunk_score(cache, z, delta_z)`` -> per-parameter
    scores of the trunk, given delta_z = d log pi / d z. The Gaussian head
    (mu = W z + b; log sigma a free vector or a second linear head on z) and
    its closed-form score live here.
    """

    sequential = False
    # log pi(a_h | tau_h) depends only on the step's observation and index h
    # (``distribution(obs, steps)``), so an update may take the unmasked steps as
    # a flat batch of rows (`mjrl.reinforce.unmasked_rows`).
    rowwise = False

    def _init_head(self, width: int, act_dim: int, init_log_std: float,
                   min_log_std: float, max_log_std: float, state_dependent_std: bool):
        if not min_log_std < max_log_std:
            raise ValueError("min_log_std must be below max_log_std")
        self.state_dependent_std = bool(state_dependent_std)
        if self.state_dependent_std:
            self.log_std_head = nn.Linear(width, act_dim)
            nn.init.uniform_(self.log_std_head.weight, -1e-3, 1e-3)
            nn.init.constant_(self.log_std_head.bias, float(init_log_std))
        else:
            self.log_std_param = nn.Parameter(torch.full((act_dim,), float(init_log_std)))
        self.min_log_std, self.max_log_std = float(min_log_std), float(max_log_std)
        self.act_dim = act_dim

    # -- the distribution ----------------------------------------------------
    def _raw_log_std(self, z: torch.Tensor) -> torch.Tensor:
        return self.log_std_head(z) if self.state_dependent_std else self.log_std_param

    def _act_log_std(self, z: torch.Tensor) -> torch.Tensor:
        """The bounded log sigma for acting: the head in blocks of rows."""
        if self.state_dependent_std:
            raw = blocked_linear(z, self.log_std_head.weight, self.log_std_head.bias)
        else:
            raw = self.log_std_param
        return raw.clamp(self.min_log_std, self.max_log_std)

    @property
    def log_std(self) -> torch.Tensor:
        """The state-independent log sigma ``[act_dim]`` (bounded)."""
        if self.state_dependent_std:
            raise AttributeError("log sigma depends on the state; use distribution(obs)")
        return self.log_std_param.clamp(self.min_log_std, self.max_log_std)

    def distribution(self, obs: torch.Tensor, steps: torch.Tensor | None = None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, log sigma) for ``obs``; log sigma broadcasts against mu.

        ``steps`` (the step index h of each sample) matters only to the
        time-indexed policies; by default ``obs`` is time-major from h = 0.
        """
        z, _ = self._features(obs, steps)
        mean = self.mean_layer(z)
        return mean, self._raw_log_std(z).clamp(self.min_log_std, self.max_log_std)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The mean action mu, ``[..., act_dim]`` (the deterministic mode)."""
        return self.distribution(obs)[0]

    def log_prob(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """log pi(a_h | tau_h), ``[...]`` for ``obs`` ``[..., obs_dim]``."""
        mean, log_std = self.distribution(obs)
        return gaussian_log_prob(action, mean, log_std)

    @torch.no_grad()
    def mean_log_std(self, obs: torch.Tensor) -> float:
        """Average log sigma (over ``obs`` when it depends on the state)."""
        if not self.state_dependent_std:
            return self.log_std.detach().mean().item()
        return float(self.distribution(obs)[1].mean())

    # -- acting --------------------------------------------------------------
    @staticmethod
    def _sample(mean, log_std, generator, deterministic, noise=None):
        """a = mu + sigma eps; eps ~ N(0, I) is ``noise`` when given (per-episode
        seeds, `mjrl.seeding`), else drawn from ``generator``."""
        if deterministic:
            return mean
        if noise is None:
            noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return mean + torch.exp(log_std) * noise

    @torch.no_grad()
    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None,
            deterministic: bool = False, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Sample a ~ pi(. | o), or return mu(o) when ``deterministic`` (memoryless only)."""
        mean, log_std = self.distribution(obs)
        return self._sample(mean, log_std, generator, deterministic, noise)

    def initial_memory(self, n: int):
        """The memory at the start of an episode (None for a memoryless policy)."""
        return None

    @torch.no_grad()
    def step(self, obs: torch.Tensor, h: int, memory, generator: torch.Generator | None = None,
             deterministic: bool = False, noise: torch.Tensor | None = None):
        """One control step of a rollout: (a_h ``[N, act_dim]``, next memory)."""
        return self.act(obs, generator, deterministic, noise), memory

    # -- the analytic score --------------------------------------------------
    @torch.no_grad()
    def score(self, obs: torch.Tensor, action: torch.Tensor) -> dict[str, torch.Tensor]:
        """g = d/dtheta log pi(a | tau_h) per sample.

        Returns ``{parameter name: [..., *parameter.shape]}`` for every
        parameter, one score per sample (the leading dims of ``obs``). The
        Gaussian head (mean layer, log sigma) is closed form here; the trunk
        producing z comes from ``_trunk_score``.
        """
        z, cache = self._features(obs)
        out, delta_z = self._head_score(z.detach(), action)
        out.update(self._trunk_score(cache, z, delta_z))
        return out

    @torch.no_grad()
    def _head_score(self, z: torch.Tensor, action: torch.Tensor):
        """Scores of mu = W z + b and log sigma, and delta_z = d log pi / d z."""
        mean = self.mean_layer(z)
        raw = self._raw_log_std(z)
        log_std = raw.clamp(self.min_log_std, self.max_log_std)
        s_mu, s_ls = gaussian_score(action, mean, log_std)
        # The clamp passes the gradient only inside the bounds.
        inside = ((raw >= self.min_log_std) & (raw <= self.max_log_std)).to(s_ls.dtype)
        s_ls = s_ls * inside
        out = {"mean_layer.weight": _outer(s_mu, z), "mean_layer.bias": s_mu}
        delta_z = s_mu @ self.mean_layer.weight
        if self.state_dependent_std:
            out["log_std_head.weight"] = _outer(s_ls, z)
            out["log_std_head.bias"] = s_ls
            delta_z = delta_z + s_ls @ self.log_std_head.weight
        else:
            out["log_std_param"] = s_ls.expand(mean.shape)
        return out, delta_z


def steps_like(obs: torch.Tensor) -> torch.Tensor:
    """Step index h of each sample of a time-major ``[H, N, d]`` (or ``[H, d]``) batch."""
    if obs.dim() < 2:
        raise ValueError("a time-indexed policy needs time-major observations [H, N, obs_dim]")
    H = obs.shape[0]
    return torch.arange(H).view(H, *([1] * (obs.dim() - 2))).expand(obs.shape[:-1])
