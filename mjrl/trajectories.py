"""What a rollout returns: `Trajectories`, and the `Buffers` its lanes fill.

Arrays are time-major ``[H, N, ...]``; learning data is float32, physics state
float64. ``mask[h, n] = 1`` while episode n is running at step h; after a
termination (or a divergence) the remaining steps are absorbing: masked out,
costing nothing, their rows zeros (`absorb`, `canonical`). Reaching H
truncates an episode, it does not terminate it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch

from mjrl.errors import PluginError

# Learning data is float32: a larger value would turn into inf in its buffers.
FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass
class Trajectories:
    """A batch of N episodes of H control steps.

    Attributes:
        obs: normalized observations the policy saw, ``[H, N, obs_dim]``.
        raw_obs: observations before normalization, ``[H, N, obs_dim]``.
        act: sampled actions a_h (before simulator clipping), ``[H, N, act_dim]``.
        cost: per-step costs c_h, ``[H, N]`` (0 where masked).
        mask: 1 where the step belongs to the episode, ``[H, N]``.
        terminated: episodes that reached a terminal state, ``[N]``.
        diverged: episodes whose physics diverged, ``[N]``.
        final_obs: normalized observation after the last step, ``[N, obs_dim]``.
        qpos: generalized positions at steps 0..H, ``[H+1, N, nq]`` (float64),
            or None when sampled with ``record_qpos=False``.
        time: simulation time at steps 0..H, ``[H+1, N]``.
        cut: episodes cut by the end of their slot's step budget while still
            running before H (sampled with every slot busy, `mjrl.slots`), ``[N]``
            bool; None for a batch of whole episodes.
        slot: the slot each episode ran in (global slot index), ``[N]``; None for
            a batch of whole episodes (episode n is its own stream).
    """

    obs: torch.Tensor
    raw_obs: torch.Tensor
    act: torch.Tensor
    cost: torch.Tensor
    mask: torch.Tensor
    terminated: torch.Tensor
    diverged: torch.Tensor
    final_obs: torch.Tensor
    qpos: np.ndarray | None
    time: np.ndarray
    cut: torch.Tensor | None = None
    slot: torch.Tensor | None = None

    @property
    def slots(self) -> int | None:
        """The number of slots the episodes ran in, or None (whole episodes)."""
        return None if self.slot is None else int(torch.unique(self.slot).numel())

    @property
    def finished(self) -> torch.Tensor:
        """Episodes that ended (terminated, diverged or reached H), not cut, ``[N]`` bool."""
        return torch.ones(self.n, dtype=torch.bool) if self.cut is None else ~self.cut

    @property
    def horizon(self) -> int:
        return self.cost.shape[0]

    @property
    def n(self) -> int:
        return self.cost.shape[1]

    @property
    def episode_cost(self) -> torch.Tensor:
        """Undiscounted total cost c(tau) of each episode, ``[N]``."""
        return (self.cost * self.mask).sum(0)

    @property
    def env_steps(self) -> int:
        return int(self.mask.sum().item())


# Fields of `Trajectories` indexed [N, ...]; every other array field is
# time-major [H or H+1, N, ...] and is joined along axis 1.
EPISODE_MAJOR = frozenset({"terminated", "diverged", "final_obs", "cut", "slot"})


def concat(parts: list[Trajectories]) -> Trajectories:
    """Join shares of one batch (lanes, Ray actors), in episode order, into one."""
    if len(parts) == 1:
        return parts[0]
    out = {}
    for f in dataclasses.fields(Trajectories):
        values = [getattr(p, f.name) for p in parts]
        if values[0] is None:
            out[f.name] = None
            continue
        axis = 0 if f.name in EPISODE_MAJOR else 1
        if isinstance(values[0], torch.Tensor):
            out[f.name] = torch.cat(values, axis)
        else:
            out[f.name] = np.concatenate(values, axis)
    return Trajectories(**out)


class Buffers:
    """The trajectory arrays of N episodes; each lane writes its block of columns."""

    def __init__(self, H: int, N: int, task, record_qpos: bool):
        self.raw_obs = np.zeros((H, N, task.obs_dim), dtype=np.float32)
        self.obs = np.zeros((H, N, task.obs_dim), dtype=np.float32)
        self.act = np.zeros((H, N, task.act_dim), dtype=np.float32)
        self.cost = np.zeros((H, N), dtype=np.float32)
        self.mask = np.zeros((H, N), dtype=np.float32)
        self.qpos = np.zeros((H + 1, N, task.model.nq)) if record_qpos else None
        self.time = np.zeros((H + 1, N))
        self.terminated = np.zeros(N, dtype=bool)
        self.diverged = np.zeros(N, dtype=bool)

    def view(self, lo: int, hi: int) -> dict:
        names = ("raw_obs", "obs", "act", "cost", "mask", "qpos", "time")
        out = {k: None if getattr(self, k) is None else getattr(self, k)[:, lo:hi]
               for k in names}
        out["terminated"] = self.terminated[lo:hi]
        out["diverged"] = self.diverged[lo:hi]
        return out

    def trajectories(self, final_o, normalize) -> Trajectories:
        return Trajectories(
            obs=torch.from_numpy(self.obs), raw_obs=torch.from_numpy(self.raw_obs),
            act=torch.from_numpy(self.act), cost=torch.from_numpy(self.cost),
            mask=torch.from_numpy(self.mask), terminated=torch.from_numpy(self.terminated),
            diverged=torch.from_numpy(self.diverged),
            final_obs=torch.from_numpy(normalize(final_o)),
            qpos=self.qpos, time=self.time,
        )


def absorb(task, cost_raw, diverged, done, out) -> np.ndarray:
    """Masks and costs from the per-step hooks: an episode runs at step h unless
    it diverged by the end of step h or reached a terminal state before h; from
    then on it is absorbing (masked, costing 0). Non-finite costs are the task's
    fault where the episode is running."""
    H, N = cost_raw.shape
    ends = done & ~diverged  # a termination counts while the physics is good
    first = np.full(N, H)  # the terminal step, or H (a lane stopped early may have H = 0)
    ended = ends.any(0)
    if ended.any():
        first[ended] = ends[:, ended].argmax(0)
    running = ~diverged & (np.arange(H)[:, None] <= first[None, :])
    ok = np.abs(cost_raw) <= FLOAT32_MAX  # NaN, inf and beyond float32 are not
    if not ok[running].all():
        h, n = np.argwhere(running & ~ok)[0]
        value = cost_raw[h, n]
        what = "non-finite values" if not np.isfinite(value) else "values beyond float32's range"
        raise PluginError(f"task {task.name!r}: cost() returned {what} ({value:g} at control "
                          f"step {h})")
    out["mask"][:H] = running
    out["cost"][:H] = np.where(running, cost_raw, 0.0)
    out["terminated"][:] = ends.any(0)
    # diverged while it ran (a divergence after the terminal state is not simulated)
    out["diverged"][:] = diverged[np.minimum(first, H - 1), np.arange(N)] if H else False
    return running


def canonical(out: dict, running: np.ndarray) -> None:
    """The rows after an episode's end hold the same values however far the loop
    ran (to H in one lane, or less in a lane whose episodes all ended early):
    masked steps are zeros, and the state rows (``qpos``, ``time``, ``[H + 1]``)
    repeat the state after the episode's last running step. Nothing reads them
    (replays stop at the episode's length); this keeps lanes bit-identical to one."""
    idle = ~running
    if not idle.any():
        return
    for key in ("raw_obs", "obs", "act"):
        out[key][:running.shape[0]][idle] = 0
    length = running.sum(0)  # the running steps are a prefix of each episode
    rows = np.minimum(np.arange(out["time"].shape[0])[:, None], length[None, :])
    out["time"][...] = np.take_along_axis(out["time"], rows, 0)
    if out["qpos"] is not None:
        out["qpos"][...] = np.take_along_axis(out["qpos"], rows[..., None], 0)
