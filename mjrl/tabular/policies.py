"""Tabular policies implementing the protocol of `mjrl.tabular` (softmax, sigmoid, a
thresholded Gaussian) and their Fisher information."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from mjrl.tabular.models import L, R


def _softmax(z: np.ndarray) -> np.ndarray:
    e = np.exp(z - z.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


class SoftmaxPolicy:
    """pi(a | x) = softmax_a(phi_a(x) . theta), logits linear in theta, any number of actions.

    ``features`` is ``[K, A, P]`` (phi_a(x) = sum_k x_k features[k, a] for an input
    x in R^K: the one-hot of an observation index, or a belief) or ``[A, P]``
    (the same for every input). The score is

        g_theta(a, x) = phi_a(x) - sum_b pi(b | x) phi_b(x).

    ``acts_on`` is "observation" (x = an index o) or "belief" (x = b ``[..., S]``).
    """

    def __init__(self, theta, features, acts_on: str = "observation"):
        self.features = np.asarray(features, float)
        if self.features.ndim not in (2, 3):
            raise ValueError("features must be [A, P] or [K, A, P]")
        self.theta = np.broadcast_to(np.asarray(theta, float), self.features.shape[-1:]).copy()
        if acts_on not in ("observation", "belief"):
            raise ValueError(f"acts_on must be 'observation' or 'belief', not {acts_on!r}")
        if acts_on == "belief" and self.features.ndim != 3:
            raise ValueError("a belief-state policy needs features [S, A, P]")
        self.acts_on = acts_on

    @classmethod
    def tabular(cls, n_inputs: int, n_actions: int, theta=0.0,
                acts_on: str = "observation") -> SoftmaxPolicy:
        """One logit per (input, action): theta[k * A + a], P = K A."""
        K, A = n_inputs, n_actions
        features = np.eye(K * A).reshape(K, A, K * A)
        return cls(theta, features, acts_on)

    @property
    def n_params(self) -> int:
        return self.features.shape[-1]

    @property
    def n_actions(self) -> int:
        return self.features.shape[-2]

    def with_theta(self, theta) -> SoftmaxPolicy:
        return SoftmaxPolicy(theta, self.features, self.acts_on)

    def _phi(self, x) -> np.ndarray:
        """phi_a(x), ``[..., A, P]``."""
        if self.features.ndim == 2:
            shape = np.shape(x)[:-1] if self.acts_on == "belief" else np.shape(x)
            return np.broadcast_to(self.features, (*shape, *self.features.shape))
        if self.acts_on == "belief":
            return np.einsum("...k,kap->...ap", np.asarray(x, float), self.features)
        return self.features[np.asarray(x, int)]

    def probs(self, x) -> np.ndarray:
        """pi(. | x), ``[..., A]``."""
        return _softmax(self._phi(x) @ self.theta)

    def score(self, x, a) -> np.ndarray:
        """g_theta(a, x), ``[..., P]``."""
        phi = self._phi(x)
        mean = np.einsum("...a,...ap->...p", _softmax(phi @ self.theta), phi)
        a = np.asarray(a, int)
        return np.take_along_axis(phi, a[..., None, None], -2)[..., 0, :] - mean

    def fisher(self, x) -> np.ndarray:
        """sum_a pi(a | x) g g^T, ``[..., P, P]``."""
        phi = self._phi(x)
        pi = _softmax(phi @ self.theta)
        g = phi - np.einsum("...a,...ap->...p", pi, phi)[..., None, :]
        return np.einsum("...a,...ap,...aq->...pq", pi, g, g)

    def module(self) -> SoftmaxModule:
        return SoftmaxModule(self.features, self.theta)


class SigmoidPolicy(SoftmaxPolicy):
    """P(R | o) = sigmoid(theta_k), L otherwise; k = 0 (shared) or k = o (per observation).

    A `SoftmaxPolicy` with logits (0, theta_k). The action scores
    (d/dtheta log pi): R: 1 - sigmoid(theta_k), L: -sigmoid(theta_k), in
    component k; 0 in the others.
    """

    def __init__(self, theta, per_observation: bool = False):
        theta = np.atleast_1d(np.asarray(theta, float))
        P = len(theta)
        if per_observation:
            features = np.zeros((P, 2, P))
            features[np.arange(P), R, np.arange(P)] = 1.0
        else:
            if P != 1:
                raise ValueError("a shared sigmoid policy has one parameter")
            features = np.array([[0.0], [1.0]])
        super().__init__(theta, features)
        self.per_observation = per_observation

    def with_theta(self, theta) -> SigmoidPolicy:
        return SigmoidPolicy(theta, self.per_observation)


class SoftmaxModule(nn.Module):
    """`SoftmaxPolicy` in torch: log pi(a | x) with autograd, for `mjrl.reinforce`.

    ``obs`` ``[..., K]`` is the policy's input as the trainer stores it (the
    one-hot observation, or the belief); ``act`` ``[..., 1]`` the action index
    as a float, as a rollout stores actions. The parameter is float32, as the
    training policies' are.
    """

    def __init__(self, features, theta):
        super().__init__()
        self.register_buffer("features", torch.as_tensor(np.asarray(features), dtype=torch.float32))
        self.theta = nn.Parameter(torch.as_tensor(np.asarray(theta), dtype=torch.float32))

    def logits(self, obs: torch.Tensor) -> torch.Tensor:
        if self.features.dim() == 2:
            return (self.features @ self.theta).expand(*obs.shape[:-1], -1)
        return torch.einsum("...k,kap,p->...a", obs.to(self.theta.dtype), self.features,
                            self.theta)

    def log_prob(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        logp = torch.log_softmax(self.logits(obs), -1)
        return logp.gather(-1, act[..., :1].long()).squeeze(-1)


class GaussianThresholdPolicy:
    """A linear Gaussian action u ~ N(w . x_o + b, sigma^2) that the environment turns
    into a move: R if u > 0, else L (two actions).

    This is `mjrl.policies.GaussianLinear` (one action dimension) on the one-hot
    observation x_o, so the learner records and scores u, as it does in MuJoCo;
    the move is part of the environment. The move's probability is a probit,

        P(R | o) = Phi(z),  z = (w_o + b) / sigma,

    and its score (the expected Gaussian score given the move) is
    d log P / d mu = phi(z) / (sigma Phi(z)) for R, -phi(z) / (sigma (1 - Phi(z)))
    for L, and d log P / d log sigma = -mu d log P / d mu.
    theta = (log sigma, w_0, ..., w_{K-1}, b): the order of GaussianLinear's
    ``parameters()`` (log_std_param, mean_layer.weight, mean_layer.bias).

    `fisher` is the Gaussian's own (what npg's KL measures), not the move's:
    (x; 1)(x; 1)^T / sigma^2 for the mean's parameters and 2 for log sigma.
    """

    acts_on = "observation"

    def __init__(self, theta, n_obs: int):
        self.n_obs = int(n_obs)
        self.theta = np.asarray(theta, float).reshape(self.n_obs + 2).copy()

    @property
    def n_params(self) -> int:
        return self.n_obs + 2

    def with_theta(self, theta) -> GaussianThresholdPolicy:
        return GaussianThresholdPolicy(theta, self.n_obs)

    def _mean(self, o) -> tuple[np.ndarray, float]:
        log_std, w, b = self.theta[0], self.theta[1:self.n_obs + 1], self.theta[-1]
        return w[np.asarray(o, int)] + b, float(np.exp(log_std))

    def _mean_features(self, o) -> np.ndarray:
        """d mu / d theta: (0, x_o, 1), ``[..., P]``."""
        o = np.asarray(o, int)
        out = np.zeros((*o.shape, self.n_params))
        out[..., 1:self.n_obs + 1] = np.eye(self.n_obs)[o]
        out[..., -1] = 1.0
        return out

    def probs(self, o) -> np.ndarray:
        from scipy.special import ndtr

        mean, std = self._mean(o)
        p = ndtr(mean / std)
        return np.stack([1.0 - p, p], -1)

    def score(self, o, a) -> np.ndarray:
        from scipy.special import log_ndtr

        mean, std = self._mean(o)
        z = mean / std
        # ratio = phi(z) / P(move), with P(R) = Phi(z), P(L) = Phi(-z); in logs for stability.
        sign = np.where(np.asarray(a) == R, 1.0, -1.0)
        ratio = np.exp(-0.5 * z * z - 0.5 * np.log(2 * np.pi) - log_ndtr(sign * z))
        d_mu = sign * ratio / std
        out = d_mu[..., None] * self._mean_features(o)
        out[..., 0] = -d_mu * mean  # d log P / d log sigma = d log P / d mu * (-mu)
        return out

    def fisher(self, o) -> np.ndarray:
        _, std = self._mean(o)
        m = self._mean_features(o)
        out = np.einsum("...p,...q->...pq", m, m) / std ** 2
        out[..., 0, 0] = 2.0
        return out

    def draw(self, o, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        mean, std = self._mean(o)
        u = mean + std * rng.standard_normal(np.shape(mean))
        return np.where(u > 0, R, L), u[..., None]

    def module(self):
        from mjrl.policies import GaussianLinear

        policy = GaussianLinear(self.n_obs, 1, init_log_std=float(self.theta[0]))
        with torch.no_grad():
            policy.mean_layer.weight.copy_(torch.as_tensor(self.theta[None, 1:self.n_obs + 1]))
            policy.mean_layer.bias.fill_(float(self.theta[-1]))
        return policy


def acts_on_belief(policy) -> bool:
    return getattr(policy, "acts_on", "observation") == "belief"


def policy_fisher(policy, x) -> np.ndarray:
    """``policy.fisher(x)``, or sum_a pi(a | x) g g^T for a policy without one."""
    if hasattr(policy, "fisher"):
        return policy.fisher(x)
    pi = policy.probs(x)
    A = pi.shape[-1]
    g = np.stack([policy.score(x, np.full(np.shape(pi)[:-1], a, int)) for a in range(A)], -2)
    return np.einsum("...a,...ap,...aq->...pq", pi, g, g)


