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
"""

from __future__ import annotations

import math

import torch

from mjrl.rollout import Trajectories


def gradient_samples(psi: torch.Tensor, scores: torch.Tensor,
                     mask: torch.Tensor) -> torch.Tensor:
    """Per-trajectory gradient samples g_n = sum_h mask Psi_h g_h, ``[N, P]``.

    ``psi``, ``mask``: ``[H, N]``; ``scores``: ``[H, N, P]``.
    """
    return ((psi * mask).unsqueeze(-1) * scores).sum(0)


def sgd_step(theta: torch.Tensor, g: torch.Tensor, lr: float) -> torch.Tensor:
    """The notes' update theta_{t+1} = theta_t - eta g_t."""
    return theta - lr * g


def make_optimizer(name: str, params, lr: float) -> torch.optim.Optimizer:
    """"sgd" (theta <- theta - eta g, the notes' rule) or "adam"."""
    if name == "sgd":
        return torch.optim.SGD(params, lr=lr)
    if name == "adam":
        return torch.optim.Adam(params, lr=lr)
    raise ValueError(f"optimizer must be 'sgd' or 'adam', not {name!r}")


def surrogate(policy, traj: Trajectories, advantages: torch.Tensor) -> torch.Tensor:
    """L(theta) = mean_n sum_h mask Psi log pi(a_h | tau_h); its gradient is g.

    ``traj.obs`` is time-major from h = 0, so time-indexed and recurrent
    policies see each episode's whole history (the gradient flows through it).
    """
    logp = policy.log_prob(traj.obs, traj.act)  # [H, N]
    return (traj.mask * advantages.detach() * logp).sum(0).mean()


def update(policy, optimizer: torch.optim.Optimizer, traj: Trajectories,
           advantages: torch.Tensor, max_grad_norm: float | None = None) -> dict:
    """One gradient step on the surrogate. Returns loss, grad norm and whether skipped."""
    optimizer.zero_grad()
    loss = surrogate(policy, traj, advantages)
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
