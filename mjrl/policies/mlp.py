"""Feed-forward Gaussian policies: the MLP, the affine policy, the MLP with
time-correlated noise, and the time-varying MLP mu = MLP(o_h, phi(h))."""

from __future__ import annotations

import math

import torch
from torch import nn

from mjrl.policies.gaussian import (
    ACTIVATION_FNS,
    ACTIVATIONS,
    GaussianPolicy,
    _activation_grad,
    _outer,
    blocked_linear,
    gaussian_log_prob,
    steps_like,
)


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

    rowwise = True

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

    def gauss_newton_fisher(self, obs: torch.Tensor, steps: torch.Tensor | None = None):
        """v -> F v, the mean Fisher information over the rows ``obs`` (step indices
        ``steps``) in closed form; None when log sigma depends on the state.

        With a state-independent sigma the KL's Hessian at theta_old is exactly
        the Gauss-Newton matrix: for the mean's parameters J^T diag(1 / sigma^2) J / n
        (J = d mu / d theta per row; the term with the second derivative of mu is
        multiplied by mu - mu_old = 0), and 2 I for each log sigma inside its
        bounds (0 where the clamp holds it), with no cross terms. J v is a forward
        tangent through the layers and J^T u their backpropagation, both over the
        activations computed once here: the same F v as double backpropagation
        through `mjrl.reinforce.mean_kl`, at about half the arithmetic.
        """
        if self.state_dependent_std:
            return None
        names = [n for n, p in self.named_parameters() if p.requires_grad]
        known = {f"trunk.{k}.{w}" for k in range(len(self.trunk)) for w in ("weight", "bias")}
        known |= {"mean_layer.weight", "mean_layer.bias", "log_std_param"}
        if not set(names) <= known:
            return None
        params = dict(self.named_parameters())
        shapes = [params[n].shape for n in names]
        sizes = [params[n].numel() for n in names]
        f = ACTIVATION_FNS[self.activation]
        with torch.no_grad():
            x = self._inputs(obs, steps)
            xs, slopes = [x], []
            for layer in self.trunk:
                u = nn.functional.linear(x, layer.weight, layer.bias)
                x = f(u)
                slopes.append(_activation_grad(self.activation, u, x))
                xs.append(x)
            raw = self.log_std_param
            inside = ((raw >= self.min_log_std) & (raw <= self.max_log_std)).to(raw.dtype)
            precision = torch.exp(-2.0 * raw.clamp(self.min_log_std, self.max_log_std)) / len(xs[0])
        trunk, head = self.trunk, self.mean_layer

        @torch.no_grad()
        def product(v: torch.Tensor) -> torch.Tensor:
            part = {n: t.view(shape) for n, t, shape in
                    zip(names, torch.split(v, sizes), shapes, strict=True)}

            dx = None  # d x_k along v (the inputs do not depend on theta)
            for k, layer in enumerate(trunk):
                du = _affine_tangent(xs[k], part.get(f"trunk.{k}.weight"),
                                     part.get(f"trunk.{k}.bias"))
                if dx is not None:
                    du = du + dx @ layer.weight.T
                dx = slopes[k] * du
            dmean = _affine_tangent(xs[-1], part.get("mean_layer.weight"),
                                    part.get("mean_layer.bias"))
            if dx is not None:
                dmean = dmean + dx @ head.weight.T
            u = dmean * precision  # diag(1 / sigma^2) J v / n
            out = {"mean_layer.weight": u.T @ xs[-1], "mean_layer.bias": u.sum(0)}
            delta = u @ head.weight
            for k in reversed(range(len(trunk))):
                du = delta * slopes[k]
                out[f"trunk.{k}.weight"] = du.T @ xs[k]
                out[f"trunk.{k}.bias"] = du.sum(0)
                if k:
                    delta = du @ trunk[k].weight
            if "log_std_param" in part:
                out["log_std_param"] = 2.0 * part["log_std_param"] * inside
            return torch.cat([out[n].reshape(-1) for n in names])

        return product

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


def _affine_tangent(x: torch.Tensor, d_weight, d_bias) -> torch.Tensor:
    """d (x W^T + b) along (d_weight, d_bias), for inputs x that do not move."""
    out = x @ d_weight.T if d_weight is not None else 0.0
    return out + d_bias if d_bias is not None else out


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
    rowwise = False  # log pi of a step depends on the previous step's residual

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
        steps = steps_like(obs) if steps is None else steps
        return torch.cat([obs, time_features(steps, self.horizon).to(obs.dtype)], -1)

    @torch.no_grad()
    def step(self, obs, h, memory, generator=None, deterministic=False, noise=None):
        steps = torch.full(obs.shape[:-1], h, dtype=torch.long)
        return self._act(obs, steps, generator, deterministic, noise), memory
