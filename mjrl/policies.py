"""Gaussian policies with analytic log-probabilities and analytic scores.

Every policy here is a diagonal Gaussian over actions. Given the partial
trajectory tau_h (for a memoryless policy just the observation o_h) it has a
mean mu and a log standard deviation log sigma, and

    log pi(a | tau_h) = sum_i [ -(a_i - mu_i)^2 / (2 sigma_i^2) - log sigma_i - log(2 pi) / 2 ]

The notes' *action score* g_theta(a, tau_h) = d/dtheta log pi(a | tau_h) has a
closed form in the Gaussian's parameters,

    d log pi / d mu_i        = (a_i - mu_i) / sigma_i^2
    d log pi / d log sigma_i = (a_i - mu_i)^2 / sigma_i^2 - 1

and `score` chains it through the layers producing mu and log sigma.

**Actions outside the actuator range.** The sampled action a is what gets
scored; clipping to the actuator ``ctrlrange`` happens in the simulator, after
the policy. The score therefore stays exact: clipping is part of the
environment, whose probabilities do not depend on theta.

The policy classes (all share `GaussianPolicy`; none is a copy of another):

| class | mean mu | sees |
|---|---|---|
| `GaussianMLP` | MLP(o_h) | the current observation (memoryless, stationary) |
| `GaussianLinear` | W o_h + b (the MLP with no hidden layer) | the current observation |
| `TimeVaryingGaussian` | MLP(o_h, phi(h)) | observation and time features phi(h) (nonstationary) |
| `OpenLoopGaussian` | m_h, one learnable mean per step | only the step index h (open loop) |
| `RecurrentGaussian` | linear(GRU/LSTM state) | the whole history o_1..o_h (stateful) |

Sequences are time-major: ``obs`` ``[H, N, obs_dim]`` starts at step h = 0 of
every episode. `log_prob(obs, act)` and `score(obs, act)` take such sequences;
memoryless policies also accept any ``[..., obs_dim]`` batch.

A rollout calls `act(obs_h)` for memoryless stationary policies (the fast path)
and `step(obs_h, h, memory)` for the rest (``sequential = True``); the memory
(recurrent state) starts from `initial_memory(n)` at every episode start.

**Acting in fixed blocks of rows.** `act` and `step` compute their layers with
`blocked_linear`, 32 rows per matrix product, so the action of an episode does
not depend on which other episodes share the batch beyond its block: the
sampler's lanes (blocks of episodes, one per thread, starting at multiples of 32)
get bit for bit the actions the whole batch would. `distribution`, `log_prob` and
`score`, which see whole batches of samples and carry gradients, use the layers'
own matrix products; the two agree to float32 rounding.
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

POLICIES = ("mlp", "linear", "time-varying", "open-loop", "gru", "lstm")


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
    CPUs rounds a set of rows differently inside a larger product than alone (an
    AVX-512 Xeon with MKL: 60 of 660 lane-sized blocks of rows differed in the last
    bits, for layers of 1-128 outputs; a Zen 1 EPYC: none at multiples of 4 rows).
    With every product of the same fixed shape, any set of whole blocks, such as a
    lane of episodes starting at a multiple of ``block``, gets bit for bit what it
    gets inside the whole batch. The cost is one product per block instead of one
    per layer: nothing for lanes of 32 episodes; in one lane (one thread) on
    half-cheetah, about 2% of the sampler's throughput at 64 episodes and 3-4% at
    256 (measured interleaved against one product per layer).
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


class GaussianMLP(GaussianPolicy):
    """mu(o) = MLP(o); log sigma state-independent (default) or a linear head on the trunk.

    Args:
        obs_dim, act_dim: sizes of o and a.
        hidden: hidden layer sizes, e.g. (64, 64); () gives an affine policy.
        activation: "tanh", "relu" or "elu".
        init_log_std: initial value of every log sigma_i.
        min_log_std, max_log_std: log sigma is clamped into this range.
        state_dependent_std: log sigma(o) = W' z(o) + b' on the last hidden layer.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...] = (64, 64),
                 activation: str = "tanh", init_log_std: float = -0.5,
                 min_log_std: float = -5.0, max_log_std: float = 2.0,
                 state_dependent_std: bool = False):
        super().__init__()
        self.activation = activation
        self.trunk = nn.ModuleList()
        width = self._input_dim(obs_dim)
        for h in hidden:
            self.trunk.append(nn.Linear(width, h))
            width = h
        self.mean_layer = nn.Linear(width, act_dim)
        # A small last layer starts the policy near mu = 0, which keeps early
        # exploration governed by sigma rather than by a random mean.
        nn.init.uniform_(self.mean_layer.weight, -1e-3, 1e-3)
        nn.init.zeros_(self.mean_layer.bias)
        self._init_head(width, act_dim, init_log_std, min_log_std, max_log_std,
                        state_dependent_std)
        self.obs_dim = obs_dim

    def _input_dim(self, obs_dim: int) -> int:
        return obs_dim

    def _inputs(self, obs: torch.Tensor, steps: torch.Tensor | None = None) -> torch.Tensor:
        return obs

    def _features(self, obs, steps=None):
        x = self._inputs(obs, steps)
        cache = [(x, None)]
        act = ACTIVATIONS[self.activation]()
        for layer in self.trunk:
            u = layer(x)
            x = act(u)
            cache.append((x, u))
        return x, cache

    @torch.no_grad()
    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None,
            deterministic: bool = False, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Sample a ~ pi(. | o): `GaussianPolicy.act`, in fixed blocks of rows.

        The sampler calls this once per control step, so it skips the module
        machinery (hooks, the score cache), and it computes every layer with
        `blocked_linear`: a block of 32 episodes gets the same actions whatever
        batch it is in. ``distribution(obs)`` gives the same to float32 rounding
        (tests/test_policies.py).
        """
        return self._act(obs, None, generator, deterministic, noise)

    def _act(self, obs, steps, generator, deterministic, noise) -> torch.Tensor:
        mean, z = self.mean_features(obs, steps)
        if deterministic:
            return mean
        return self._sample(mean, self._act_log_std(z), generator, False, noise)

    def mean_features(self, obs: torch.Tensor, steps: torch.Tensor | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu(o), last hidden layer z(o)) in blocks of 32 rows (`blocked_linear`),
        for acting; no ``no_grad`` of its own: the sampler calls it inside one.
        """
        f = ACTIVATION_FNS[self.activation]
        x = self._inputs(obs, steps)
        for layer in self.trunk:
            x = f(blocked_linear(x, layer.weight, layer.bias))
        return blocked_linear(x, self.mean_layer.weight, self.mean_layer.bias), x

    def _trunk_score(self, cache, z, delta_z):
        """Backpropagation written out: delta_u = delta_z * f'(u); dW = delta_u x^T."""
        out = {}
        with torch.no_grad():
            for k in reversed(range(len(self.trunk))):
                post, pre = cache[k + 1]
                delta_u = delta_z * _activation_grad(self.activation, pre, post)
                x_in = cache[k][0]
                out[f"trunk.{k}.weight"] = _outer(delta_u, x_in)
                out[f"trunk.{k}.bias"] = delta_u
                delta_z = delta_u @ self.trunk[k].weight
        return out


class CorrelatedGaussianMLP(GaussianMLP):
    """`GaussianMLP` whose exploration noise is correlated in time, an AR(1) process:

        a_h = mu(o_h) + sigma e_h,   e_0 = xi_0,   e_h = phi e_{h-1} + sqrt(1 - phi^2) xi_h

    with xi_h ~ N(0, I) white, so that every e_h ~ N(0, I) and corr(e_h, e_{h+k}) =
    phi^k (a correlation time of -1 / ln phi control steps). White noise at a short
    control step averages out in the plant's motion; correlated noise of the same
    sigma moves it further. Given the history the action is Gaussian, so the density
    stays analytic:

        pi(a_h | tau_h) = N(mu(o_h) + phi (a_{h-1} - mu(o_{h-1})), sigma^2 (1 - phi^2))

    for h >= 1, and N(mu(o_0), sigma^2) at h = 0: a policy with memory (the last
    residual), whose log-probability depends on theta through mu(o_h) and
    mu(o_{h-1}). `log_prob` takes time-major ``[H, N, .]`` sequences from h = 0.
    The deterministic policy (evaluation, recordings) is mu(o_h), as for
    `GaussianMLP`; `act` samples the marginal N(mu(o), sigma^2) of one step.
    sigma is state-independent. There is no analytic `score`: the training update
    differentiates `log_prob` with autograd, as it does for every policy.
    """

    sequential = True

    def __init__(self, obs_dim: int, act_dim: int, noise_correlation: float, **kw):
        if not 0.0 < noise_correlation < 1.0:
            raise ValueError("noise_correlation must lie in (0, 1)")
        if kw.get("state_dependent_std"):
            raise ValueError("correlated noise needs a state-independent sigma")
        super().__init__(obs_dim, act_dim, **kw)
        self.phi = float(noise_correlation)

    @torch.no_grad()
    def step(self, obs, h, memory, generator=None, deterministic=False, noise=None):
        """a_h and the memory e_h (None until the first stochastic step)."""
        mean, _ = self.mean_features(obs)
        if deterministic:
            return mean, memory
        if noise is None:
            noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        e = noise if h == 0 else self.phi * memory + math.sqrt(1.0 - self.phi ** 2) * noise
        return mean + torch.exp(self.log_std) * e, e

    def conditional(self, obs: torch.Tensor, action: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, log sigma) of pi(a_h | tau_h), each ``[H, N, act_dim]``."""
        if obs.dim() != 3:
            raise ValueError("correlated noise: log_prob takes time-major sequences "
                             "[H, N, obs_dim] starting at h = 0")
        mu, log_std = self.distribution(obs)
        resid = action - mu
        mean = mu + self.phi * torch.cat([torch.zeros_like(resid[:1]), resid[:-1]])
        shrink = torch.full((obs.shape[0], 1, 1), 0.5 * math.log1p(-self.phi ** 2),
                            dtype=mu.dtype)
        shrink[0] = 0.0
        return mean, (log_std + shrink).expand_as(mean)

    def log_prob(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        mean, log_std = self.conditional(obs, action)
        return gaussian_log_prob(action, mean, log_std)

    def score(self, obs, action):
        raise NotImplementedError("CorrelatedGaussianMLP has no analytic score; "
                                  "differentiate log_prob")


class GaussianLinear(GaussianMLP):
    """An affine policy mu(o) = W o + b: `GaussianMLP` with no hidden layer."""

    def __init__(self, obs_dim: int, act_dim: int, init_log_std: float = -0.5,
                 min_log_std: float = -5.0, max_log_std: float = 2.0,
                 state_dependent_std: bool = False):
        super().__init__(obs_dim, act_dim, (), "tanh", init_log_std, min_log_std, max_log_std,
                         state_dependent_std)


def time_features(h: torch.Tensor, horizon: int) -> torch.Tensor:
    """phi(h) = (t, t^2, t^3) with t = h / H, ``[..., 3]``."""
    t = (h.to(torch.float32) / float(horizon)).unsqueeze(-1)
    return torch.cat([t, t.pow(2), t.pow(3)], -1)


def _steps_like(obs: torch.Tensor) -> torch.Tensor:
    """Step index h of each sample of a time-major ``[H, N, d]`` (or ``[H, d]``) batch."""
    if obs.dim() < 2:
        raise ValueError("a time-indexed policy needs time-major observations [H, N, obs_dim]")
    H = obs.shape[0]
    return torch.arange(H).view(H, *([1] * (obs.dim() - 2))).expand(obs.shape[:-1])


class TimeVaryingGaussian(GaussianMLP):
    """Nonstationary: mu = MLP(o_h, phi(h)), the time step enters as features phi(h).

    ``obs`` passed to `log_prob`/`score` must be time-major, starting at h = 0.
    Steps at or past ``horizon`` see t >= 1 (the features extrapolate).
    """

    sequential = True
    N_TIME_FEATURES = 3

    def __init__(self, obs_dim: int, act_dim: int, horizon: int, **kw):
        self.horizon = int(horizon)
        super().__init__(obs_dim, act_dim, **kw)

    def _input_dim(self, obs_dim: int) -> int:
        return obs_dim + self.N_TIME_FEATURES

    def _inputs(self, obs: torch.Tensor, steps: torch.Tensor | None = None) -> torch.Tensor:
        steps = _steps_like(obs) if steps is None else steps
        return torch.cat([obs, time_features(steps, self.horizon).to(obs.dtype)], -1)

    @torch.no_grad()
    def step(self, obs, h, memory, generator=None, deterministic=False, noise=None):
        steps = torch.full(obs.shape[:-1], h, dtype=torch.long)
        return self._act(obs, steps, generator, deterministic, noise), memory


class OpenLoopGaussian(GaussianPolicy):
    """Open loop: mu_h = m_h, one learnable mean action per time step; observations ignored.

    The mean table ``mean_table`` is ``[H, act_dim]``; steps at or past H
    use the last row. The log sigma is state-independent.
    """

    sequential = True

    def __init__(self, obs_dim: int, act_dim: int, horizon: int, init_log_std: float = -0.5,
                 min_log_std: float = -5.0, max_log_std: float = 2.0):
        super().__init__()
        self.horizon, self.obs_dim = int(horizon), obs_dim
        self.mean_table = nn.Parameter(torch.zeros(self.horizon, act_dim))
        self._init_head(0, act_dim, init_log_std, min_log_std, max_log_std, False)

    def _rows(self, steps: torch.Tensor) -> torch.Tensor:
        return self.mean_table[steps.clamp(max=self.horizon - 1)]

    def distribution(self, obs, steps=None):
        mean = self._rows(_steps_like(obs) if steps is None else steps)
        return mean, self.log_std.expand(mean.shape)

    @torch.no_grad()
    def step(self, obs, h, memory, generator=None, deterministic=False, noise=None):
        mean = self._rows(torch.full(obs.shape[:-1], h, dtype=torch.long))
        return self._sample(mean, self.log_std, generator, deterministic, noise), memory

    def score(self, obs, action):
        """d log pi / d m_k = [h == k] (a - m_h) / sigma^2; d / d log sigma as usual."""
        with torch.no_grad():
            steps = _steps_like(obs)
            mean, log_std = self.distribution(obs)
            s_mu, s_ls = gaussian_score(action, mean, log_std)
            raw = self.log_std_param
            inside = ((raw >= self.min_log_std) & (raw <= self.max_log_std)).to(s_ls.dtype)
            onehot = nn.functional.one_hot(steps.clamp(max=self.horizon - 1), self.horizon)
            table = onehot.to(s_mu.dtype).unsqueeze(-1) * s_mu.unsqueeze(-2)
            return {"mean_table": table, "log_std_param": s_ls * inside}


class RecurrentGaussian(GaussianPolicy):
    """Stateful: z_h = GRU/LSTM(z_{h-1}, o_h), mu = W z_h + b, z_0 = 0 at episode start.

    `log_prob(obs, act)` runs the recurrent cell over the whole time-major
    sequence, so the REINFORCE gradient flows back through every earlier step
    (backpropagation through time). In a rollout, `step` carries the memory.
    """

    sequential = True

    def __init__(self, obs_dim: int, act_dim: int, cell: str = "gru", size: int = 64,
                 init_log_std: float = -0.5, min_log_std: float = -5.0,
                 max_log_std: float = 2.0, state_dependent_std: bool = False):
        super().__init__()
        if cell not in ("gru", "lstm"):
            raise ValueError(f"cell must be 'gru' or 'lstm', not {cell!r}")
        self.cell, self.size, self.obs_dim = cell, int(size), obs_dim
        self.rnn = (nn.GRU if cell == "gru" else nn.LSTM)(obs_dim, self.size)
        self.mean_layer = nn.Linear(self.size, act_dim)
        nn.init.uniform_(self.mean_layer.weight, -1e-3, 1e-3)
        nn.init.zeros_(self.mean_layer.bias)
        self._init_head(self.size, act_dim, init_log_std, min_log_std, max_log_std,
                        state_dependent_std)

    def initial_memory(self, n: int):
        zero = torch.zeros(1, n, self.size)
        return (zero, zero.clone()) if self.cell == "lstm" else zero

    def _features(self, obs, steps=None):
        seq = obs if obs.dim() == 3 else obs.unsqueeze(1)
        z, _ = self.rnn(seq, self.initial_memory(seq.shape[1]))
        z = z if obs.dim() == 3 else z.squeeze(1)
        return z, obs

    @torch.no_grad()
    def step(self, obs, h, memory, generator=None, deterministic=False, noise=None):
        """One step of the cell (`_cell_update`), its input and hidden projections in
        blocks of 32 rows (`blocked_linear`); the memory is the module's ``[1, N,
        size]`` state (a pair (h, c) for the LSTM)."""
        lstm = self.cell == "lstm"
        h, c = (memory[0][0], memory[1][0]) if lstm else (memory[0], None)
        gi = blocked_linear(obs, self.rnn.weight_ih_l0, self.rnn.bias_ih_l0)
        gh = blocked_linear(h, self.rnn.weight_hh_l0, self.rnn.bias_hh_l0)
        z, c, _ = self._cell_update(gi, gh, h, c)
        memory = (z.unsqueeze(0), c.unsqueeze(0)) if lstm else z.unsqueeze(0)
        mean = blocked_linear(z, self.mean_layer.weight, self.mean_layer.bias)
        if deterministic:
            return mean, memory
        return self._sample(mean, self._act_log_std(z), generator, False, noise), memory

    def act(self, obs, generator=None, deterministic=False, noise=None):
        raise TypeError("a recurrent policy acts through step(obs, h, memory), which carries "
                        "its memory; mjrl.rollout.sample does that")

    def _cell_forward(self, seq: torch.Tensor):
        """Run the cell step by step from zero memory, keeping what BPTT needs.

        PyTorch's equations. GRU (gates r, z, n):
            r = sig(W_ir x + b_ir + W_hr h + b_hr),  z = sig(W_iz x + ... ),
            n = tanh(W_in x + b_in + r * (W_hn h + b_hn)),  h' = (1 - z) n + z h.
        LSTM (gates i, f, g, o): [i f g o] = act(W_ih x + b_ih + W_hh h + b_hh),
            c' = f c + i g,  h' = o tanh(c').
        """
        W_ih, W_hh = self.rnn.weight_ih_l0, self.rnn.weight_hh_l0
        b_ih, b_hh = self.rnn.bias_ih_l0, self.rnn.bias_hh_l0
        H, N = seq.shape[:2]
        h = torch.zeros(N, self.size, dtype=seq.dtype)
        c = torch.zeros_like(h)
        steps = []
        for k in range(H):
            gi, gh = seq[k] @ W_ih.T + b_ih, h @ W_hh.T + b_hh
            h_new, c, gates = self._cell_update(gi, gh, h, c)
            steps.append(dict(x=seq[k], h=h, **gates))
            h = h_new
        return steps

    def _cell_update(self, gi: torch.Tensor, gh: torch.Tensor, h: torch.Tensor, c):
        """The cell's equations (`_cell_forward`'s docstring) from the input and hidden
        projections gi = W_ih x + b_ih and gh = W_hh h + b_hh: (h', c', the gates
        BPTT needs); the GRU passes c through unchanged."""
        if self.cell == "gru":
            ir, iz, inn = gi.chunk(3, -1)
            hr, hz, hn = gh.chunk(3, -1)
            r, z = torch.sigmoid(ir + hr), torch.sigmoid(iz + hz)
            n = torch.tanh(inn + r * hn)
            return (1 - z) * n + z * h, c, dict(r=r, z=z, n=n, hn=hn)
        i, f, g, o = (gi + gh).chunk(4, -1)
        i, f, g, o = torch.sigmoid(i), torch.sigmoid(f), torch.tanh(g), torch.sigmoid(o)
        c_new = f * c + i * g
        tc = torch.tanh(c_new)
        return o * tc, c_new, dict(c=c, i=i, f=f, g=g, o=o, tc=tc)

    @torch.no_grad()
    def _trunk_score(self, cache, z, delta_z):
        """The recurrent core's score in closed form: backpropagation through time.

        The score at step t is delta_z_t . d z_t / d w, which collects the weight's
        effect on z_t through every earlier step k <= t. All targets t run
        backwards together: ``dh[t]`` is d log pi_t / d h_k while k goes H-1 .. 0,
        and each step adds its outer products into the per-target weight scores.
        """
        obs = cache
        seq, d = (obs, delta_z) if obs.dim() == 3 else (obs.unsqueeze(1), delta_z.unsqueeze(1))
        H, N = seq.shape[:2]
        W_hh = self.rnn.weight_hh_l0
        steps = self._cell_forward(seq)
        dh = torch.zeros(H, N, self.size, dtype=seq.dtype)  # [target t, n, size]
        dc = torch.zeros_like(dh)
        G = W_hh.shape[0]
        gW_ih = torch.zeros(H, N, G, seq.shape[-1], dtype=seq.dtype)
        gW_hh = torch.zeros(H, N, G, self.size, dtype=seq.dtype)
        gb_ih = torch.zeros(H, N, G, dtype=seq.dtype)
        gb_hh = torch.zeros_like(gb_ih)
        for k in reversed(range(H)):
            dh[k] += d[k]  # target k enters at its own output z_k = h_k
            st = steps[k]
            if self.cell == "gru":
                r, zg, n = st["r"], st["z"], st["n"]
                da_n = dh * (1 - zg) * (1 - n * n)
                da_z = dh * (st["h"] - n) * zg * (1 - zg)
                da_r = da_n * st["hn"] * r * (1 - r)
                d_in = torch.cat([da_r, da_z, da_n], -1)
                d_hid = torch.cat([da_r, da_z, da_n * r], -1)
                dh_prev = dh * zg
            else:
                i, f, g, o, tc = st["i"], st["f"], st["g"], st["o"], st["tc"]
                dct = dc + dh * o * (1 - tc * tc)
                d_in = torch.cat([dct * g * i * (1 - i), dct * st["c"] * f * (1 - f),
                                  dct * i * (1 - g * g), dh * tc * o * (1 - o)], -1)
                d_hid = d_in
                dh_prev = torch.zeros_like(dh)
                dc = dct * f
            gW_ih += _outer(d_in, st["x"].expand(H, *st["x"].shape))
            gb_ih += d_in
            gW_hh += _outer(d_hid, st["h"].expand(H, *st["h"].shape))
            gb_hh += d_hid
            dh = dh_prev + d_hid @ W_hh
        out = {"rnn.weight_ih_l0": gW_ih, "rnn.weight_hh_l0": gW_hh,
               "rnn.bias_ih_l0": gb_ih, "rnn.bias_hh_l0": gb_hh}
        return out if obs.dim() == 3 else {k: v.squeeze(1) for k, v in out.items()}


def make_policy(kind: str, obs_dim: int, act_dim: int, horizon: int, *,
                hidden: tuple[int, ...] = (64, 64), activation: str = "tanh",
                init_log_std: float = -0.5, min_log_std: float = -5.0,
                max_log_std: float = 2.0, state_dependent_std: bool = False,
                rnn_size: int = 64, noise_correlation: float = 0.0) -> GaussianPolicy:
    """Build the policy class named ``kind`` (one of `POLICIES`); an "mlp" with
    ``noise_correlation`` phi > 0 is a `CorrelatedGaussianMLP`."""
    std = dict(init_log_std=init_log_std, min_log_std=min_log_std, max_log_std=max_log_std)
    if kind == "open-loop":
        return OpenLoopGaussian(obs_dim, act_dim, horizon, **std)
    std["state_dependent_std"] = state_dependent_std
    if noise_correlation and kind != "mlp":
        raise ValueError("noise_correlation applies to the mlp policy only")
    if kind == "mlp" and noise_correlation:
        return CorrelatedGaussianMLP(obs_dim, act_dim, noise_correlation, hidden=tuple(hidden),
                                     activation=activation, **std)
    if kind == "mlp":
        return GaussianMLP(obs_dim, act_dim, tuple(hidden), activation, **std)
    if kind == "linear":
        return GaussianLinear(obs_dim, act_dim, **std)
    if kind == "time-varying":
        return TimeVaryingGaussian(obs_dim, act_dim, horizon, hidden=tuple(hidden),
                                   activation=activation, **std)
    if kind in ("gru", "lstm"):
        return RecurrentGaussian(obs_dim, act_dim, kind, rnn_size, **std)
    raise ValueError(f"unknown policy {kind!r}; choose one of {', '.join(POLICIES)}")
