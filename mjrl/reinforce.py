"""The REINFORCE gradient and update step.

With advantages A[h, n] (cost-to-go minus baseline), the gradient estimate of
J(theta) = E[c(tau)] is

    g = mean_n sum_h mask[h, n] A[h, n] d/dtheta log pi(a[h, n] | o[h, n])

obtained as the gradient of the surrogate L(theta) = mean_n sum_h mask A log pi.
Cost is minimized: theta <- theta - eta g (here through the optimizer).
A non-finite loss or gradient skips the update rather than poisoning theta.
"""

from __future__ import annotations

import math

import torch

from mjrl.rollout import Trajectories


def surrogate(policy, traj: Trajectories, advantages: torch.Tensor) -> torch.Tensor:
    """L(theta) = mean_n sum_h mask A log pi(a | o); its gradient is g."""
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
