"""`sample()`: run a policy on a BatchSim for H steps and return `Trajectories`.

Per control step: observe, normalize, act (one batched policy forward for the
N episodes, `mjrl.actors`), one native simulator call, then the task's cost and
termination hooks. A BatchSim with several lanes is sampled lane by lane
(`mjrl.lanes`), with the same episodes bit for bit. The arrays, masks and
absorbing steps are `mjrl.trajectories`'.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch

from mjrl.actors import make_actor, takes_noise
from mjrl.errors import PluginError
from mjrl.lanes import Turn, run_lanes, slice_state
from mjrl.normalizer import ObsNormalizer
from mjrl.seeding import EpisodeSeeds
from mjrl.sim import BatchSim
from mjrl.task import Task
from mjrl.trajectories import FLOAT32_MAX, Buffers, Trajectories, absorb, canonical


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
            given, ``generator`` is not used. `sample_seeded` passes both, drawn
            per episode (`mjrl.seeding`).
    """
    with torch_threads(1), torch.no_grad():
        return _sample(policy, sim, normalizer, rng, generator, deterministic,
                       horizon, record_qpos, start, noise)


def sample_seeded(policy, sim, normalizer: ObsNormalizer, seeds: EpisodeSeeds,
                  horizon: int) -> Trajectories:
    """Sample the ``seeds.n`` episodes of ``seeds`` on ``sim`` (which has ``seeds.n`` slots).

    ``sim`` is a `BatchSim`, or an adapter's `EnvSim`, which cannot be set to
    a given state and resets its environments from one generator instead.
    """
    noise = torch.from_numpy(seeds.noise(horizon, sim.task.act_dim))
    if isinstance(sim, BatchSim):
        return sample(policy, sim, normalizer, start=seeds.initial_states(sim.task),
                      noise=noise, horizon=horizon)
    return sample(policy, sim, normalizer, rng=seeds.batch_rng(), noise=noise, horizon=horizon)


@contextmanager
def torch_threads(count: int) -> Iterator[None]:
    """torch's intra-op thread count set to ``count`` meanwhile, then as it was."""
    previous = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _sample(policy, sim, normalizer, rng, generator, deterministic, horizon, record_qpos,
            start=None, noise=None):
    task = sim.task
    H = horizon or task.horizon
    N = sim.n
    buf = Buffers(H, N, task, record_qpos)
    normalize = _normalizer_fn(normalizer)
    state = sim.reset(rng) if start is None else sim.set_state(start)
    if not _use_lanes(sim, policy, deterministic, noise):
        actor = make_actor(policy, N, generator, deterministic, noise)
        final_o = _run(actor, sim, normalize, state, buf.view(0, N), H)
        return buf.trajectories(final_o, normalize)
    if not deterministic and noise is None:
        # the draws a single lane would make, in the same order: same episodes
        noise = torch.stack([torch.randn((N, task.act_dim), generator=generator,
                                         dtype=_param_dtype(policy)) for _ in range(H)])

    def run(lo, hi, lane, stop, turn):
        lane_state = lane.set_state(slice_state(state, lo, hi))
        with torch_threads(1), torch.no_grad():  # per thread
            actor = make_actor(policy, hi - lo, None, deterministic,
                               None if noise is None else noise[:, lo:hi])
            return _run(actor, lane, normalize, lane_state, buf.view(lo, hi), H, stop, turn)

    final_o = np.concatenate(run_lanes(sim, run))
    return buf.trajectories(final_o, normalize)


def _use_lanes(sim, policy, deterministic: bool, noise) -> bool:
    """Lanes need the action noise up front (or none): a policy that cannot take
    ``noise=`` is sampled in one lane."""
    if getattr(sim, "lanes", 1) <= 1:
        return False
    return deterministic or noise is not None or takes_noise(policy)


def _param_dtype(policy) -> torch.dtype:
    for p in policy.parameters():
        return p.dtype
    return torch.float32


def _run(actor, sim, normalize, state, out: dict, H: int,
         stop: threading.Event | None = None, turn: Turn | None = None) -> np.ndarray:
    """Roll ``sim`` (started at ``state``) for H steps, writing into the arrays of
    ``out`` (``[H, n, ...]`` views); returns the raw observation after the last step.

    The loop does only what the next action needs (observe, normalize, act,
    step) plus the task's cost and termination hooks; masks, absorbing costs and
    the cost checks are formed for all steps at once afterwards. Episodes that
    ended (terminated or diverged) are held still: a `BatchSim` no longer
    simulates them, since every later step of theirs is masked.
    """
    task = sim.task
    N, obs_dim = sim.n, task.obs_dim
    raw_obs, obs, act = out["raw_obs"], out["obs"], out["act"]
    qpos, time = out["qpos"], out["time"]
    record_qpos = qpos is not None
    step_fn = sim.step if isinstance(sim, BatchSim) else None  # views: see BatchSim.state
    if step_fn is not None and turn is not None:
        step_fn = turn.around(step_fn)
    cost_raw = np.zeros((H, N))
    diverged = np.zeros((H, N), dtype=bool)  # diverged by the end of step h (sticky)
    done = np.zeros((H, N), dtype=bool)  # terminal(x_{h+1})
    cost_name = _cost_name(task)
    # The task hook being called and the control step it is at, for a fault's message:
    # a hook that raises is the plugin's fault, like one returning the wrong shape.
    hook, at = "observe()", 0
    try:
        o = _observe(task, state, N, obs_dim, 0)
        ended = np.zeros(N, dtype=bool)  # terminated or diverged: absorbing from the next step
        steps = 0
        for h in range(H):
            if stop is not None and stop.is_set():
                break
            hook = None
            if record_qpos:
                qpos[h] = state.qpos
            time[h] = state.time
            raw_obs[h] = o
            normalize(o, out=obs[h])
            a_np = actor(torch.from_numpy(obs[h]), h).numpy()
            act[h] = a_np
            a_np = a_np.astype(np.float64)
            if step_fn is None:
                next_state = sim.step(a_np)
            else:  # ended episodes are masked from here on: not simulated
                next_state = step_fn(a_np, copy=False, hold=ended if ended.any() else None)
            hook, at = cost_name, h
            cost_raw[h] = _checked(task.name, task.transition_cost(state, a_np, next_state),
                                   (N,), cost_name, h)
            diverged[h] = sim.diverged
            hook = "terminal()"
            d = task.terminal(next_state)
            if d is not None:
                done[h] = _terminal(task.name, d, N, h)
            ended |= diverged[h] | done[h]
            state = next_state
            hook, at = "observe()", h + 1
            o = _observe(task, state, N, obs_dim, h + 1)
            steps += 1
            if ended.all():  # every later step is masked: nothing is left to simulate
                break
    except PluginError:
        raise
    except Exception as exc:
        if hook is None:  # not inside a task hook: not the plugin's fault
            raise
        raise hook_fault(task, hook, at, exc) from None
    if record_qpos:
        qpos[steps] = state.qpos
    time[steps] = state.time
    running = absorb(task, cost_raw[:steps], diverged[:steps], done[:steps], out)
    canonical(out, running)
    if ended.any():
        o = o.copy()
        o[ended] = 0.0
    return o


def _normalizer_fn(normalizer):
    """``normalize(o, out=None)``: ``normalizer(o)`` as float32 numpy (into ``out``
    when given), with the statistics read once.

    The statistics are fixed while sampling, so an `ObsNormalizer` is applied
    in numpy with the same float64 arithmetic (bit-identical to its forward;
    max then min is ``clip``); any other callable is called as is.
    """
    def finish(x, out):
        if out is None:
            return x.astype(np.float32)
        out[...] = x
        return out

    if type(normalizer) is not ObsNormalizer:
        return lambda o, out=None: finish(np.asarray(normalizer(o), dtype=np.float32), out)
    if not normalizer.enabled or float(normalizer.count) <= 0:
        return lambda o, out=None: finish(o, out)
    mean = normalizer.mean.double().numpy().copy()
    std = np.sqrt(normalizer.var.double().numpy() + normalizer.eps)
    clip = float(normalizer.clip)

    def normalize(o, out=None):
        x = np.subtract(o, mean)
        np.divide(x, std, out=x)
        np.maximum(x, -clip, out=x)
        return finish(np.minimum(x, clip, out=x), out)

    return normalize


def _cost_name(task) -> str:
    """``cost()``, or ``transition_cost()`` for a task that defines its cost over the step."""
    base = getattr(task, "base", task)  # a task under options costs as its base does
    return ("transition_cost()" if type(base).transition_cost is not Task.transition_cost
            else "cost()")


def _observe(task, state, n: int, obs_dim: int, h: int) -> np.ndarray:
    o = _checked(task.name, task.observe(state), (n, obs_dim), "observe()", h)
    if not np.abs(o).max(initial=0.0) <= FLOAT32_MAX:  # NaN, inf, or beyond float32
        what = ("non-finite values" if not np.isfinite(o).all()
                else "values beyond float32's range")
        raise PluginError(f"task {task.name!r}: observe() returned {what} "
                          f"(at control step {h})")
    return o


def hook_fault(task, hook: str, at: int, exc: Exception) -> PluginError:
    """The plugin's error for an exception raised inside task hook ``hook`` at control
    step ``at``: one line naming the task, the hook, the exception and the step."""
    return PluginError(f"task {task.name!r}: {hook} raised {type(exc).__name__}: "
                       f"{' '.join(str(exc).split())} (at control step {at})")


def _checked(name: str, value, shape: tuple, what: str, h: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise PluginError(f"task {name!r}: {what} returned {type(value).__name__}, not a "
                          f"numeric array (at control step {h})") from None
    if arr.shape != shape:
        raise PluginError(f"task {name!r}: {what} returned shape {arr.shape}, expected {shape} "
                          f"(at control step {h})")
    return arr


def _terminal(name: str, value, n: int, h: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != (n,):
        raise PluginError(f"task {name!r}: terminal() returned shape {arr.shape}, expected "
                          f"({n},) or None (at control step {h})")
    return arr.astype(bool, copy=False)
