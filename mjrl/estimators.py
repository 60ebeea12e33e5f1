"""Per-step weights Psi of the REINFORCE estimators: the forms, discounting, baselines, GAE.

Every estimator here has the shape

    g = sum_h Psi_h g_theta(a_h, tau_h),    g_theta = d/dtheta log pi_theta(a_h | tau_h)

with a per-step weight Psi_h multiplying the action score at step h. This
module computes Psi; `mjrl.reinforce` multiplies it into scores (or
log-probabilities). Arrays are time-major ``[H, N]``, steps h = 0..H-1;
``mask`` is 1 on the steps inside the episode. The same functions serve the
MuJoCo training loop (`mjrl.learner`) and the tabular exactness checks
(`mjrl.tabular`, tests/test_training_gradient.py); they only see tensors.
The baselines b(tau_h) are `mjrl.baselines`; docs/estimators.md derives each
estimator.

The estimators (``estimator``) with ``discount_from="start"`` are unbiased
sample estimates of the gradient of the discounted objective J = E[sum_j gamma^j c_j]:

    "total"       Psi_h = sum_j gamma^j c_j            form 1: c(tau) times every score
    "cost-to-go"  Psi_h = sum_{j>=h} gamma^j c_j       form 2: the past costs dropped
    "advantage"   Psi_h = gamma^h (C_h - b(tau_h))     form 2 minus a baseline

where C_h = sum_{j>=h} gamma^(j-h) c_j. "advantage" is a sample estimate: with
b = V it weighs each score by a one-sample estimate C_h - V_h of the advantage
Q - V. The third form of the theorem, sum_a pi(a | tau_h) g_theta(a) Q(tau_h, a),
needs Q for every action, including those not taken; only `mjrl.tabular`
(`q_form_gradient`), where the model can be solved, computes it.

``discount_from="step"`` weighs every step's cost-to-go from that step,
Q = E[sum_{j>=h} gamma^(j-h) c_j]: every Psi_h above is multiplied by
gamma^(-h), so cost-to-go becomes C_h and the advantage C_h - b. Its
expectation is not the gradient of any objective for gamma < 1 (it weighs
late steps as much as early ones). (For "total" that gives
sum_j gamma^(j-h) c_j; its expectation still equals that of C_h, because the
past-cost part has zero mean given tau_h.) gamma = 1 is the undiscounted
finite-horizon objective, for which both conventions coincide.

A baseline b(tau_h) that does not depend on a_h (fitted on earlier batches)
leaves the expectation unchanged. GAE(lambda < 1) replaces C_h - b by a sum
of one-step errors of b as a value function; it leaves the expectation
unchanged only if b is the exact value V_h, and is biased otherwise.

Termination and truncation: after an episode terminates its steps are masked
and cost nothing, and nothing is owed after the terminal state. An episode
still running at H is *truncated*: by default nothing is owed after H either
(the finite-horizon objective); a ``bootstrap`` value V(o_H) may be given for
the state after H, and it is applied to truncated episodes only, never to
terminated ones. An episode cut at length L < H by its slot's step budget
(`mjrl.slots`) is truncated too: ``truncated`` names it, and the bootstrap
V(o_L) is owed after its step L - 1 (docs/estimators.md, "Cut episodes").
"""

from __future__ import annotations

import numpy as np
import torch

ESTIMATORS = ("total", "cost-to-go", "advantage")
DISCOUNT_FROM = ("start", "step")


def discounted_cumsum(x: torch.Tensor, discount: float) -> torch.Tensor:
    """y_h = sum_{j >= h} discount^(j - h) x_j along axis 0 (time), vectorized."""
    import scipy.signal  # here, not at module level: `import mjrl` need not pay for it

    arr = x.detach().double().numpy()[::-1]
    y = scipy.signal.lfilter([1.0], [1.0, -float(discount)], arr, axis=0)[::-1]
    return torch.from_numpy(np.array(y, order="C")).to(x.dtype)  # a copy: no negative strides


def _owed(mask: torch.Tensor, bootstrap: torch.Tensor | None,
          terminated: torch.Tensor | None, truncated: torch.Tensor | None) -> torch.Tensor:
    """The value owed after each episode's last step, placed at row L (its length)
    of an ``[H + 1, N]`` array: the bootstrap for truncated episodes, else 0.

    By default the truncated episodes are those still running at H that did not
    terminate; ``truncated`` (``[N]`` bool) names them instead, such as the
    episodes cut before H by a slot's step budget (`mjrl.slots`).
    """
    H, N = mask.shape[0], mask.shape[1]
    owed = torch.zeros((H + 1, *mask.shape[1:]), dtype=mask.dtype)
    if bootstrap is None:
        return owed
    if truncated is None:
        truncated = mask[-1].bool()
        if terminated is not None:
            truncated = truncated & ~terminated.bool()
    length = mask.sum(0).round().long()
    owed[length, torch.arange(N)] = bootstrap.to(mask.dtype) * truncated.to(mask.dtype)
    return owed


def cost_to_go(cost: torch.Tensor, mask: torch.Tensor, discount: float,
               bootstrap: torch.Tensor | None = None,
               terminated: torch.Tensor | None = None,
               truncated: torch.Tensor | None = None) -> torch.Tensor:
    """C_h = sum_{j >= h} gamma^(j-h) mask_j c_j (+ gamma^(L-h) V(o_L) if truncated), ``[H, N]``.

    ``bootstrap`` (``[N]``), if given, is a value of the state o_L after each
    episode's last step (L its length), owed only by truncated episodes: by
    default those still running at H and not ``terminated`` (``[N]`` bool; an
    episode can terminate on the last step), or the ones ``truncated`` names.
    """
    c = cost * mask
    if bootstrap is not None:
        H = c.shape[0]
        c = torch.cat([c, torch.zeros_like(c[:1])], 0) + _owed(mask, bootstrap, terminated,
                                                                truncated)
        return discounted_cumsum(c, discount)[:H] * mask
    return discounted_cumsum(c, discount) * mask


def discount_factors(horizon: int, discount: float, discount_from: str) -> torch.Tensor:
    """gamma^h for "start" (0-based h), ones for "step", ``[H]``."""
    if discount_from not in DISCOUNT_FROM:
        raise ValueError(f"discount_from must be one of {DISCOUNT_FROM}, not {discount_from!r}")
    if discount_from == "step":
        return torch.ones(horizon, dtype=torch.float64)
    return float(discount) ** torch.arange(horizon, dtype=torch.float64)


def gae(cost: torch.Tensor, mask: torch.Tensor, values: torch.Tensor, discount: float,
        lam: float, bootstrap: torch.Tensor | None = None,
        terminated: torch.Tensor | None = None,
        truncated: torch.Tensor | None = None) -> torch.Tensor:
    """Generalized advantage estimation, ``[H, N]``.

        delta_h = c_h + gamma V_{h+1} - V_h,   A_h = sum_{l >= 0} (gamma lam)^l delta_{h+l}

    with V = ``values`` (the baseline), V after a termination = 0 and V after an
    episode's last step = the bootstrap (truncated episodes, see `cost_to_go`)
    or 0. lam = 1 gives C_h - V_h exactly; lam = 0 gives the one-step delta_h.
    """
    m = mask
    v = values * m
    v_next = torch.cat([v[1:] * m[1:], torch.zeros_like(v[:1])], 0)
    if bootstrap is not None:
        v_next = v_next + _owed(m, bootstrap, terminated, truncated)[1:]
    delta = (cost * m + discount * v_next - v) * m
    return discounted_cumsum(delta, discount * lam) * m


def psi(cost: torch.Tensor, mask: torch.Tensor, discount: float,
        estimator: str = "advantage", discount_from: str = "step",
        baseline: torch.Tensor | None = None, gae_lambda: float = 1.0,
        bootstrap: torch.Tensor | None = None,
        terminated: torch.Tensor | None = None,
        truncated: torch.Tensor | None = None) -> torch.Tensor:
    """The weight Psi_h of the score at step h for the chosen form, ``[H, N]``.

    Args:
        cost, mask: ``[H, N]``.
        discount: gamma in [0, 1].
        estimator: "total" (form 1), "cost-to-go" (form 2) or "advantage" (form 2 minus a baseline).
        discount_from: "start" (gamma^j, exact) or "step" (gamma^(j-h), heuristic).
        baseline: b(tau_h) ``[H, N]`` for "advantage" (None = 0).
        gae_lambda: lambda < 1 uses GAE(lambda) with ``baseline`` as V.
        bootstrap, terminated, truncated: see `cost_to_go`.
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}, not {estimator!r}")
    H = cost.shape[0]
    w = discount_factors(H, discount, discount_from).to(cost.dtype).view(H, *[1] * (cost.dim() - 1))
    C = cost_to_go(cost, mask, discount, bootstrap, terminated, truncated)
    if estimator == "total":
        # sum_j gamma^j c_j = C_0, the same for every h; "step" rescales by gamma^-h.
        total = C[:1].expand_as(C)
        if discount_from == "start":
            return total * mask
        start = discount_factors(H, discount, "start").to(cost.dtype).view_as(w)
        return total / start * mask
    if estimator == "cost-to-go":
        return C * w * mask
    b = torch.zeros_like(C) if baseline is None else baseline.to(C.dtype)
    if gae_lambda < 1.0:
        adv = gae(cost, mask, b, discount, gae_lambda, bootstrap, terminated, truncated)
    else:
        adv = (C - b) * mask
    return adv * w


def explained_variance(prediction: torch.Tensor, target: torch.Tensor,
                       mask: torch.Tensor) -> float:
    """1 - Var[target - prediction] / Var[target] over the unmasked steps."""
    m = mask.bool()
    t, p = target[m], prediction[m]
    if t.numel() < 2:  # no variance to explain (and torch warns about the degrees of freedom)
        return float("nan")
    var = t.var()
    return float("nan") if var <= 0 else float(1.0 - (t - p).var() / var)


def normalize(adv: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Standardize advantages over the unmasked steps (masked steps stay 0)."""
    m = mask.bool()
    if m.sum() < 2:
        return adv * mask
    v = adv[m]
    return (adv - v.mean()) / (v.std() + 1e-8) * mask
