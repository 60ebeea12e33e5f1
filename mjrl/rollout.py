"""`sample()`: run a policy on a BatchSim for H steps and return `Trajectories`.

One batched torch forward for all N episodes per control step, then one
native simulator call. Arrays are time-major ``[H, N, ...]``; learning data is
float32. ``mask[h, n] = 1`` while episode n is running at step h; after a
termination (or a divergence) the remaining steps are absorbing: masked out
and costing nothing. Reaching H truncates an episode, it does not terminate it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mjrl.errors import PluginError
from mjrl.normalizer import ObsNormalizer
from mjrl.sim import BatchSim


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


def _checked(name: str, value, shape: tuple, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise PluginError(f"task {name!r}: {what} returned shape {arr.shape}, expected {shape}")
    return arr


def sample(policy, sim: BatchSim, normalizer: ObsNormalizer,
           rng: np.random.Generator | None = None,
           generator: torch.Generator | None = None, deterministic: bool = False,
           horizon: int | None = None, record_qpos: bool = True, start=None,
           noise: torch.Tensor | None = None) -> Trajectories:
    """Roll out ``policy`` for ``horizon`` (default: the task's H) control steps.

    Per control step: one batched policy forward for all N episodes, then one
    native simulator call advancing all N by the frame skip. Torch runs on one
    thread meanwhile, so it does not fight the simulator's threads.

    Args:
        policy: a module with ``act(obs, generator, deterministic)``; a policy with
            ``sequential = True`` (time-varying, open-loop, recurrent) is driven by
            ``step(obs, h, memory, ...)`` instead, its memory starting from
            ``initial_memory(N)`` at the episode start.
        sim: the batch simulator; it is reset from ``rng``.
        normalizer: maps raw observations to the policy's inputs (not updated here).
        rng: numpy generator for the initial states.
        generator: torch generator for the action noise.
        record_qpos: keep ``qpos`` ``[H+1, N, nq]`` (float64) for recording;
            without it ``Trajectories.qpos`` is None.
        start: initial `State` of the N episodes; given, ``rng`` is not used.
        noise: the action noise eps ``[H, N, act_dim]`` (a = mu + sigma eps);
            given, ``generator`` is not used. `mjrl.samplers.sample_seeded`
            passes both, drawn per episode (`mjrl.seeding`).
    """
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.no_grad():
            return _sample(policy, sim, normalizer, rng, generator, deterministic,
                           horizon, record_qpos, start, noise)
    finally:
        torch.set_num_threads(torch_threads)


def _sample(policy, sim, normalizer, rng, generator, deterministic, horizon, record_qpos,
            start=None, noise=None):
    task = sim.task
    H = horizon or task.horizon
    N = sim.n
    obs_dim, act_dim = task.obs_dim, task.act_dim
    # numpy buffers, handed to torch without copies at the end
    raw_obs = np.zeros((H, N, obs_dim), dtype=np.float32)
    obs = np.zeros((H, N, obs_dim), dtype=np.float32)
    act = np.zeros((H, N, act_dim), dtype=np.float32)
    cost = np.zeros((H, N), dtype=np.float32)
    mask = np.zeros((H, N), dtype=np.float32)
    qpos = np.zeros((H + 1, N, task.model.nq)) if record_qpos else None
    time = np.zeros((H + 1, N))
    alive = np.ones(N, dtype=bool)
    terminated = np.zeros(N, dtype=bool)
    normalize = _normalizer_fn(normalizer)

    sequential = getattr(policy, "sequential", False)
    memory = policy.initial_memory(N) if sequential else None
    state = sim.reset(rng) if start is None else sim.set_state(start)
    o = _observe(task, state, N, obs_dim)
    for h in range(H):
        if record_qpos:
            qpos[h] = state.qpos
        time[h] = state.time
        raw_obs[h] = o
        obs[h] = normalize(o)
        obs_h = torch.from_numpy(obs[h])
        # noise= only when given, so policies without that keyword still sample
        eps = {} if noise is None else {"noise": noise[h]}
        if sequential:
            a, memory = policy.step(obs_h, h, memory, generator=generator,
                                    deterministic=deterministic, **eps)
        else:
            a = policy.act(obs_h, generator=generator, deterministic=deterministic, **eps)
        a_np = a.numpy()
        act[h] = a_np
        a_np = a_np.astype(np.float64)
        next_state = sim.step(a_np)
        c = _checked(task.name, task.transition_cost(state, a_np, next_state), (N,), "cost()")
        alive &= ~sim.diverged
        if not np.isfinite(c).all() and not np.isfinite(c[alive]).all():
            raise PluginError(f"task {task.name!r}: cost() returned non-finite values")
        mask[h] = alive
        cost[h] = np.where(alive, c, 0.0)
        done = task.terminal(next_state)
        if done is not None:
            done = np.asarray(done, dtype=bool).reshape(N) & alive
            terminated |= done
            alive &= ~done
        state = next_state
        o = _observe(task, state, N, obs_dim)
    if record_qpos:
        qpos[H] = state.qpos
    time[H] = state.time
    return Trajectories(
        obs=torch.from_numpy(obs), raw_obs=torch.from_numpy(raw_obs), act=torch.from_numpy(act),
        cost=torch.from_numpy(cost), mask=torch.from_numpy(mask),
        terminated=torch.from_numpy(terminated), diverged=torch.from_numpy(sim.diverged.copy()),
        final_obs=torch.from_numpy(normalize(o)), qpos=qpos, time=time,
    )


def _normalizer_fn(normalizer):
    """``o -> normalizer(o)`` as float32 numpy, with the statistics read once.

    The statistics are fixed while sampling, so an `ObsNormalizer` is applied
    in numpy with the same float64 arithmetic (bit-identical to its forward);
    any other callable is called as is.
    """
    if type(normalizer) is not ObsNormalizer:
        return lambda o: np.asarray(normalizer(o), dtype=np.float32)
    if not normalizer.enabled or float(normalizer.count) <= 0:
        return lambda o: o.astype(np.float32)
    mean = normalizer.mean.double().numpy().copy()
    std = np.sqrt(normalizer.var.double().numpy() + normalizer.eps)
    clip = normalizer.clip
    return lambda o: np.clip((o - mean) / std, -clip, clip).astype(np.float32)


def _observe(task, state, n: int, obs_dim: int) -> np.ndarray:
    o = _checked(task.name, task.observe(state), (n, obs_dim), "observe()")
    if not np.isfinite(o).all():
        raise PluginError(f"task {task.name!r}: observe() returned non-finite values")
    return o
