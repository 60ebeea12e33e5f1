"""The REINFORCE gradient and update step.

With per-step weights Psi[h, n] from `mjrl.estimators.psi` (total cost,
cost-to-go or advantage: the three forms of the policy-gradient theorem), the
gradient estimate of J(theta) = E[c(tau)] is

    g = mean_n sum_h mask[h, n] Psi[h, n] g_theta(a[h, n], tau[h, n])

with the action score g_theta = d/dtheta log pi. Two equivalent ways:
`gradient_samples` takes explicit scores ``[H, N, P]`` (the tabular checks,
`GaussianPolicy.score`); `surrogate` is L(theta) = mean_n sum_h mask Psi log pi,
whose autograd gradient is g (training). Cost is minimized:
theta <- theta - eta g (`sgd_step`, or through a torch optimizer: SGD or Adam).
A non-finite loss or gradient skips the update rather than poisoning theta.

The natural policy gradient (`npg_update`, as in aravindr93/mjrl's NPG) steps
along F^-1 g instead, with F the Fisher information of the policy,

    F = E_tau_h[ E_{a ~ pi}[ g_theta g_theta^T ] ] = Hessian of KL(pi_old || pi_theta) at theta_old,

x = (F + lambda I)^-1 g solved by conjugate gradient on Fisher-vector products,
and the step size from the KL bound delta:

    theta <- theta - alpha x,    alpha = sqrt(2 delta / (g^T x)),

so that the quadratic model of the KL, alpha^2 x^T F x / 2, equals delta.

The products F v: for a policy whose log pi at a step depends only on that
step's observation and index (``rowwise``: the MLP, linear, time-varying and
open-loop policies) the surrogate, the KL and the products run on the flat
batch of unmasked steps, never on the padding of ended episodes; a Gaussian
with a state-independent sigma (`mjrl.policies.GaussianMLP.gauss_newton_fisher`)
gives F v in closed form, J^T diag(1 / sigma^2) J v / n for the mean's parameters
and 2 v for log sigma (the KL's Hessian at theta_old, where its gradient and the
mean's residual vanish); every other policy takes it by double backpropagation
through the Gaussian KL (`fisher_vector_product`, `mean_kl`). The products may
use a random share of the steps (``fisher_fraction``, at least
`FISHER_MIN_ROWS` of them), drawn from the generator the caller passes
(`mjrl.seeding.fisher_rng`: keyed by seed and iteration, so nothing is
checkpointed and every backend draws the same rows); the gradient and the
final KL use every step.

`step_size_factor` is the step-size schedule: the factor multiplying lr (or
delta) at an iteration, constant, linear to 0 or cosine over the run.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import torch

from mjrl.policies.gaussian import gaussian_log_prob
from mjrl.trajectories import Trajectories

# The Fisher-vector products use at least this many steps (all of them when the
# batch has fewer): below it a random share estimates F too poorly for the KL
# bound to hold (docs/performance.md, "A cheaper natural gradient").
FISHER_MIN_ROWS = 4096


def gradient_samples(psi: torch.Tensor, scores: torch.Tensor,
                     mask: torch.Tensor) -> torch.Tensor:
    """Per-trajectory gradient samples g_n = sum_h mask Psi_h g_h, ``[N, P]``.

    ``psi``, ``mask``: ``[H, N]``; ``scores``: ``[H, N, P]``.
    """
    return ((psi * mask).unsqueeze(-1) * scores).sum(0)


def sgd_step(theta: torch.Tensor, g: torch.Tensor, lr: float) -> torch.Tensor:
    """The notes' update theta_{t+1} = theta_t - eta g_t."""
    return theta - lr * g


SCHEDULES = ("constant", "linear", "cosine")
OPTIMIZERS = ("adam", "sgd", "npg")


def step_size_factor(schedule: str, iteration: int, iterations: int) -> float:
    """The factor on the step size of the update at 0-based ``iteration`` of ``iterations``.

    constant: 1; linear: 1 - i / I (1 at the first update, 1/I at the last, 0 after
    the run); cosine: (1 + cos(pi i / I)) / 2. A function of the iteration alone,
    so a resumed run takes the same steps as an uninterrupted one.
    """
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {SCHEDULES}, not {schedule!r}")
    frac = min(max(iteration / iterations, 0.0), 1.0)
    if schedule == "linear":
        return 1.0 - frac
    if schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * frac))
    return 1.0


class NPGSettings:
    """The settings of the natural-gradient update `npg_update`: the KL step size
    ``delta`` (scheduled by `set_step_size`), the conjugate-gradient iterations, the
    Fisher damping and the share of the steps the Fisher-vector products use
    (``fisher_fraction``, from the config; not checkpointed). No state carries
    across updates.

    It stands where a torch optimizer does in the learner and its checkpoint
    (``state_dict``), but it has no ``step``: `npg_update` takes the step.
    """

    def __init__(self, params, delta: float, cg_iters: int = 10, damping: float = 1e-4,
                 fisher_fraction: float = 1.0):
        self.params = list(params)
        self.delta, self.cg_iters, self.damping = float(delta), int(cg_iters), float(damping)
        self.fisher_fraction = float(fisher_fraction)

    def state_dict(self) -> dict:
        return {"delta": self.delta, "cg_iters": self.cg_iters, "damping": self.damping}

    def load_state_dict(self, sd: dict) -> None:
        self.delta = float(sd["delta"])
        self.cg_iters, self.damping = int(sd["cg_iters"]), float(sd["damping"])


def make_optimizer(name: str, params, lr: float, *, npg_delta: float = 0.05,
                   npg_cg_iters: int = 10, npg_damping: float = 1e-4,
                   npg_fisher_fraction: float = 1.0,
                   log_std_params=(), log_std_lr: float = 0.0):
    """"sgd" (theta <- theta - eta g, the notes' rule), "adam", or "npg" (`NPGSettings`).

    With ``log_std_lr > 0`` (sgd and adam only) the parameters in ``log_std_params``
    (the policy's state-independent log sigma) form their own group with that
    learning rate; a schedule scales both groups by the same factor.
    """
    params = list(params)
    if name == "npg":
        return NPGSettings(params, npg_delta, npg_cg_iters, npg_damping, npg_fisher_fraction)
    if name not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {OPTIMIZERS}, not {name!r}")
    own = {id(p) for p in log_std_params} if log_std_lr > 0 else set()
    groups = [{"params": [p for p in params if id(p) not in own], "lr": lr, "lr_scale": 1.0}]
    if own:
        groups.append({"params": [p for p in params if id(p) in own], "lr": log_std_lr,
                       "lr_scale": log_std_lr / lr})
    return (torch.optim.SGD if name == "sgd" else torch.optim.Adam)(groups, lr=lr)


def set_step_size(optimizer, value: float) -> None:
    """Set the step size: lr of a torch optimizer (times each group's ``lr_scale``,
    see `make_optimizer`), delta of `NPGSettings`."""
    if isinstance(optimizer, NPGSettings):
        optimizer.delta = float(value)
    else:
        for group in optimizer.param_groups:
            group["lr"] = float(value) * group.get("lr_scale", 1.0)


def surrogate(policy, traj: Trajectories, psi: torch.Tensor) -> torch.Tensor:
    """L(theta) = (1 / S) sum_n sum_h mask Psi log pi(a_h | tau_h); its gradient is g.

    S is the number of independent streams the batch came from: its N episodes,
    or, sampled with every slot busy (`mjrl.slots`), its S slots (a per-slot
    mean, the same divisor every iteration however many episodes the slots
    ran). A ``rowwise`` policy is evaluated on the unmasked steps only
    (`unmasked_rows`) when the batch has masked steps; any other sees
    ``traj.obs`` time-major from h = 0, so recurrent policies see each
    episode's whole history. (A batch without masked steps takes the
    time-major sum either way: the same value, rounded as it always was.)
    """
    if getattr(policy, "rowwise", False) and (getattr(traj, "slots", None) is not None
                                              or not bool((traj.mask > 0).all())):
        obs, steps, act, weights = unmasked_rows(traj, psi)
        logp = row_log_prob(policy, obs, steps, act)
        return (weights.detach() * logp).sum() / streams(traj)
    # Masked steps are zeroed in the inputs, not only in the product: an action
    # that was not finite (its episode was flagged diverged there) would make
    # 0 * log pi = NaN, and where() alone would still pass NaN gradients back.
    running = traj.mask > 0
    act = torch.where(running.unsqueeze(-1), traj.act, torch.zeros_like(traj.act))
    logp = policy.log_prob(traj.obs, act)  # [H, N]
    weighted = torch.where(running, psi.detach() * logp, torch.zeros_like(logp))
    slots = getattr(traj, "slots", None)
    return weighted.sum(0).mean() if slots is None else weighted.sum() / slots


def streams(traj) -> int:
    """The divisor of the surrogate: the batch's slots, or else its episodes."""
    slots = getattr(traj, "slots", None)
    return traj.mask.shape[1] if slots is None else int(slots)


def unmasked_rows(traj, psi: torch.Tensor | None = None):
    """(obs ``[n, obs_dim]``, step indices h ``[n]``, act ``[n, act_dim]``, psi ``[n]``)
    of the n unmasked steps, in time-major order; psi is None when not given."""
    running = traj.mask > 0
    H = running.shape[0]
    steps = torch.arange(H).view(H, *[1] * (running.dim() - 1)).expand(running.shape)
    return (traj.obs[running], steps[running], traj.act[running],
            None if psi is None else psi[running])


def row_log_prob(policy, obs: torch.Tensor, steps: torch.Tensor,
                 act: torch.Tensor) -> torch.Tensor:
    """log pi(a | o, h) of a ``rowwise`` policy for flat rows."""
    mean, log_std = policy.distribution(obs, steps)
    return gaussian_log_prob(act, mean, log_std)


def update(policy, optimizer: torch.optim.Optimizer, traj: Trajectories,
           psi: torch.Tensor, max_grad_norm: float | None = None) -> dict:
    """One gradient step on the surrogate. Returns loss, grad norm and whether skipped."""
    optimizer.zero_grad()
    loss = surrogate(policy, traj, psi)
    loss.backward()
    params = [p for p in policy.parameters() if p.grad is not None]
    grad_norm = float(torch.linalg.vector_norm(torch.stack(
        [torch.linalg.vector_norm(p.grad) for p in params])))
    loss_value = loss.item()
    if not (math.isfinite(loss_value) and math.isfinite(grad_norm)):
        optimizer.zero_grad()
        return {"loss": loss_value, "grad_norm": grad_norm, "skipped": True}
    if max_grad_norm:
        torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
    optimizer.step()
    return {"loss": loss_value, "grad_norm": grad_norm, "skipped": False}


def finite_update(step, policy, optimizer) -> dict:
    """Run ``step()``, an update of ``policy`` returning `update`'s statistics; if it
    leaves a parameter non-finite (a finite gradient times a huge step size), put the
    parameters and the optimizer's state back as they were and report it skipped,
    with ``nonfinite_parameters``. So the parameters are finite after every update."""
    params = list(policy.parameters())
    saved = [p.detach().clone() for p in params]
    state = copy.deepcopy(optimizer.state_dict())
    stats = step()
    if stats["skipped"] or all(bool(torch.isfinite(p).all()) for p in params):
        return stats
    with torch.no_grad():
        for p, value in zip(params, saved, strict=True):
            p.copy_(value)
    optimizer.load_state_dict(state)
    return {**stats, "skipped": True, "nonfinite_parameters": True}


# -- the natural policy gradient ------------------------------------------------------

def _flat(tensors, params) -> torch.Tensor:
    return torch.cat([(torch.zeros_like(p) if t is None else t).reshape(-1)
                      for t, p in zip(tensors, params, strict=True)])


def mean_kl(policy, obs: torch.Tensor, mask: torch.Tensor, old_mean: torch.Tensor,
            old_log_std: torch.Tensor, steps: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over unmasked steps of KL(pi_old(. | tau_h) || pi_theta(. | tau_h)).

    Diagonal Gaussians, per action dimension:
        log s - log s_old + (s_old^2 + (m_old - m)^2) / (2 s^2) - 1/2.
    ``obs`` ``[H, N, obs_dim]`` time-major (or any batch for memoryless policies,
    with its step indices ``steps`` for the time-indexed ones); ``mask`` its
    leading shape.
    """
    mean, log_std = _distribution(policy, obs, steps)
    log_std, old_log_std = log_std.expand_as(mean), old_log_std.expand_as(mean)
    kl = (log_std - old_log_std
          + (torch.exp(2 * old_log_std) + (old_mean - mean).pow(2)) / (2 * torch.exp(2 * log_std))
          - 0.5).sum(-1)
    return (kl * mask).sum() / mask.sum().clamp_min(1)


def _distribution(policy, obs, steps):
    return policy.distribution(obs) if steps is None else policy.distribution(obs, steps)


def fisher_vector_product(policy, obs: torch.Tensor, mask: torch.Tensor,
                          damping: float = 0.0, steps: torch.Tensor | None = None):
    """v -> (F + damping I) v at the current parameters, F the mean Fisher over ``obs``.

    F is the Hessian of `mean_kl` at theta = theta_old (the gradient there is 0,
    the Hessian of a KL at its minimum is the Fisher information), so F v is one
    more backward pass through the gradient of the KL: d/dtheta (grad KL . v).
    """
    params = [p for p in policy.parameters() if p.requires_grad]
    with torch.no_grad():
        old_mean, old_log_std = _distribution(policy, obs, steps)
    kl = mean_kl(policy, obs, mask, old_mean, old_log_std, steps)
    grad_kl = _flat(torch.autograd.grad(kl, params, create_graph=True, allow_unused=True),
                    params)

    def fvp(v: torch.Tensor) -> torch.Tensor:
        hv = torch.autograd.grad(grad_kl @ v, params, retain_graph=True, allow_unused=True)
        return _flat(hv, params) + damping * v

    return fvp


def fisher_rows(n: int, fraction: float, rng: np.random.Generator | None) -> np.ndarray | None:
    """The rows of n the Fisher-vector products use: a random ``fraction`` of them, at
    least `FISHER_MIN_ROWS` (sorted, drawn from ``rng``), or None for all n."""
    if rng is None or fraction >= 1.0:
        return None
    k = min(n, max(math.ceil(fraction * n), FISHER_MIN_ROWS))
    if k >= n:
        return None
    return np.sort(rng.choice(n, size=k, replace=False))


def row_fisher_product(policy, obs: torch.Tensor, steps: torch.Tensor, damping: float):
    """v -> (F + damping I) v over flat rows of a ``rowwise`` policy: the closed form
    of `mjrl.policies.GaussianMLP.gauss_newton_fisher` where the policy has one,
    else double backpropagation (`fisher_vector_product`)."""
    closed = getattr(policy, "gauss_newton_fisher", None)
    product = None if closed is None else closed(obs, steps)
    if product is None:
        return fisher_vector_product(policy, obs, torch.ones(len(obs)), damping, steps)
    return lambda v: product(v) + damping * v


def conjugate_gradient(matvec, b: torch.Tensor, iters: int, tol: float = 1e-10) -> torch.Tensor:
    """Solve A x = b for symmetric positive-definite A given only v -> A v (``iters`` steps)."""
    x = torch.zeros_like(b)
    r, p = b.clone(), b.clone()
    rr = r @ r
    for _ in range(iters):
        if rr <= tol:
            break
        Ap = matvec(p)
        alpha = rr / (p @ Ap)
        x += alpha * p
        r -= alpha * Ap
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


def npg_update(policy, settings: NPGSettings, traj: Trajectories,
               psi: torch.Tensor, fisher_rng: np.random.Generator | None = None) -> dict:
    """One natural-gradient step of KL ``settings.delta``. Returns loss, grad norm,
    skipped, and the KL between the old and new policy measured after the step
    (over every unmasked step).

    ``fisher_rng`` draws the share ``settings.fisher_fraction`` of the steps that
    the Fisher-vector products use (`fisher_rows`); without it they use all.
    """
    params = [p for p in policy.parameters() if p.requires_grad]
    loss = surrogate(policy, traj, psi)
    g = _flat(torch.autograd.grad(loss, params, allow_unused=True), params).detach()
    loss_value, grad_norm = loss.item(), float(torch.linalg.vector_norm(g))
    out = {"loss": loss_value, "grad_norm": grad_norm, "skipped": True, "kl": float("nan")}
    if not (math.isfinite(loss_value) and math.isfinite(grad_norm)):
        return out
    if getattr(policy, "rowwise", False):
        obs, steps, _, _ = unmasked_rows(traj)
        mask = torch.ones(len(obs))
        rows = fisher_rows(len(obs), settings.fisher_fraction, fisher_rng)
        picked = (obs, steps) if rows is None else (obs[rows], steps[rows])
        fvp = row_fisher_product(policy, *picked, settings.damping)
    else:
        obs, steps, mask = traj.obs, None, traj.mask
        fvp = fisher_vector_product(policy, obs, mask, settings.damping)
    with torch.no_grad():
        old_mean, old_log_std = _distribution(policy, obs, steps)
    x = conjugate_gradient(fvp, g, settings.cg_iters)
    gx = float(g @ x)
    if not math.isfinite(gx):
        return out
    if gx <= 0.0:  # a zero gradient (F is positive semi-definite): nothing to step along
        return {**out, "skipped": False, "kl": 0.0}
    alpha = math.sqrt(2.0 * settings.delta / gx)
    with torch.no_grad():
        theta = torch.nn.utils.parameters_to_vector(params)
        torch.nn.utils.vector_to_parameters(theta - alpha * x, params)
        kl = float(mean_kl(policy, obs, mask, old_mean, old_log_std, steps))
    return {**out, "skipped": False, "kl": kl}
