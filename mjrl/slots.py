"""Sampling with every slot busy: a fixed budget of env steps per iteration.

S slots each run T = H control steps. An episode that ends (terminates,
diverges or reaches H) is replaced in its slot by a fresh one at the next
step, so no slot idles while others run; episode k of slot s draws its
initial state and its noise from its own stream (`mjrl.seeding.SlotSeeds`).
Each slot's last episode is usually still running at T: it is *cut*, a
truncation (`Trajectories.cut`), whose value after the cut the learner takes
from the baseline (docs/estimators.md, "Cut episodes").

The slot streams ``[T, S]`` are packed episode-major, ``[H, N_episodes]``,
columns in (slot, k) order, each episode from row 0 with its mask a prefix
of its length: the layout of a batch of whole episodes, so Psi, GAE, the
baselines, metrics and recordings read it unchanged. Lanes are blocks of
slots (each lane runs its slots for exactly T steps), a Ray actor runs a
share of the slots; the episodes of a slot are the same whichever lane or
actor runs it and however many slots there are.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
import torch

from mjrl.actors import SlotActor
from mjrl.errors import PluginError
from mjrl.lanes import Turn, run_lanes
from mjrl.normalizer import ObsNormalizer
from mjrl.rollout import (
    _checked,
    _cost_name,
    _normalizer_fn,
    _observe,
    _terminal,
    hook_fault,
    sample_seeded,
    torch_threads,
)
from mjrl.seeding import EpisodeSeeds, SlotNoise, SlotSeeds
from mjrl.sim import BatchSim
from mjrl.trajectories import FLOAT32_MAX, Trajectories


def sample_share(policy, sim, normalizer: ObsNormalizer, seeds: EpisodeSeeds | SlotSeeds,
                 horizon: int) -> Trajectories:
    """Sample a share of an iteration: whole episodes (`EpisodeSeeds`,
    `mjrl.rollout.sample_seeded`) or slots kept busy (`SlotSeeds`, `sample_slots`,
    without ``qpos``: a batch of short episodes packed ``[H + 1, N_episodes, nq]`` in
    float64 would be the largest array of the batch, and only recordings read it)."""
    if isinstance(seeds, SlotSeeds):  # training batches: no recorded positions
        return sample_slots(policy, sim, normalizer, seeds, horizon, record_qpos=False)
    return sample_seeded(policy, sim, normalizer, seeds, horizon)


def sample_slots(policy, sim: BatchSim, normalizer: ObsNormalizer, seeds: SlotSeeds,
                 horizon: int, record_qpos: bool = True) -> Trajectories:
    """Run the ``seeds.n`` slots of ``seeds`` on ``sim`` (which has ``seeds.n`` rows)
    for ``horizon`` control steps each; returns their episodes packed ``[H, N_episodes]``."""
    if sim.n != seeds.n:
        raise ValueError(f"a BatchSim of {sim.n} rows cannot run {seeds.n} slots")
    with torch_threads(1), torch.no_grad():
        normalize = _normalizer_fn(normalizer)
        if sim.lanes <= 1:
            streams = [_run(policy, sim, normalize, seeds, horizon, record_qpos)]
        else:
            def run(lo, hi, lane, stop, turn):
                with torch_threads(1), torch.no_grad():  # per thread
                    return _run(policy, lane, normalize, seeds.sub(lo, hi), horizon,
                                record_qpos, stop, turn)

            streams = run_lanes(sim, run)
        return _pack(streams, sim.task, horizon, normalize)


@dataclass
class _Episodes:
    """The episodes of a block of slots as they end: where each ran in the streams."""

    slot: list = field(default_factory=list)  # index within the block
    k: list = field(default_factory=list)
    length: list = field(default_factory=list)  # running steps
    terminated: list = field(default_factory=list)
    diverged: list = field(default_factory=list)
    cut: list = field(default_factory=list)
    final_obs: list = field(default_factory=list)  # raw observation after the last step
    end_qpos: list = field(default_factory=list)  # state after the last running step
    end_time: list = field(default_factory=list)

    def add(self, slots, ks, lengths, terminated, diverged, cut, final_obs, qpos, time):
        for j, s in enumerate(slots):
            self.slot.append(int(s))
            self.k.append(int(ks[j]))
            self.length.append(int(lengths[j]))
            self.terminated.append(bool(terminated[j]))
            self.diverged.append(bool(diverged[j]))
            self.cut.append(bool(cut[j]))
            self.final_obs.append(final_obs[j])
            self.end_qpos.append(None if qpos is None else qpos[j].copy())
            self.end_time.append(float(time[j]))


@dataclass
class _Streams:
    """The slot-major records ``[T, n, ...]`` of one block of slots, and its episodes."""

    seeds: SlotSeeds
    raw_obs: np.ndarray
    obs: np.ndarray
    act: np.ndarray
    cost: np.ndarray
    running: np.ndarray  # [T, n] bool: the step belongs to an episode (not diverged there)
    step: np.ndarray  # [T, n] the episode step h of each stream step
    episode: np.ndarray  # [T, n] the slot's episode counter k
    qpos: np.ndarray | None
    time: np.ndarray
    episodes: _Episodes


def _pack(streams: list[_Streams], task, H: int, normalize) -> Trajectories:
    """The episodes of the blocks' streams (in slot order), episode-major ``[H, N]``,
    columns in (slot, k) order, written once into the batch's arrays."""
    N = sum(len(st.episodes.slot) for st in streams)
    raw_obs = np.zeros((H, N, task.obs_dim), np.float32)
    obs = np.zeros((H, N, task.obs_dim), np.float32)
    act = np.zeros((H, N, task.act_dim), np.float32)
    mask = np.zeros((H, N), np.float32)
    cost = np.zeros((H, N), np.float32)
    time = np.zeros((H + 1, N))
    record_qpos = streams[0].qpos is not None
    qpos = np.zeros((H + 1, N, task.model.nq)) if record_qpos else None
    final = np.zeros((N, task.obs_dim))
    flags = {k: np.zeros(N, dtype=bool) for k in ("terminated", "diverged", "cut")}
    slot = np.zeros(N, dtype=np.int64)
    first = 0
    for st in streams:
        ep = st.episodes
        n = st.raw_obs.shape[1]
        order = np.lexsort((np.asarray(ep.k), np.asarray(ep.slot)))
        counts = np.bincount(np.asarray(ep.slot, dtype=np.intp), minlength=n)
        offset = first + np.concatenate([[0], np.cumsum(counts)[:-1]])
        cols_here = slice(first, first + len(order))
        tt, ss = np.nonzero(st.running)
        rows = st.step[tt, ss]
        cols = offset[ss] + st.episode[tt, ss]
        c = st.cost[tt, ss]
        ok = np.abs(c) <= FLOAT32_MAX  # NaN, inf and beyond float32 are not
        if not ok.all():
            bad = np.flatnonzero(~ok)[0]
            value = c[bad]
            what = ("non-finite values" if not np.isfinite(value)
                    else "values beyond float32's range")
            raise PluginError(f"task {task.name!r}: cost() returned {what} ({value:g} at "
                              f"control step {tt[bad]})")
        cost[rows, cols] = c
        mask[rows, cols] = 1.0
        raw_obs[rows, cols] = st.raw_obs[tt, ss]
        obs[rows, cols] = st.obs[tt, ss]
        act[rows, cols] = st.act[tt, ss]
        # rows from an episode's length on repeat the state after its last running step
        time[:, cols_here] = np.asarray(ep.end_time)[order]
        time[rows, cols] = st.time[tt, ss]
        if record_qpos:
            qpos[:, cols_here] = np.stack([ep.end_qpos[i] for i in order])
            qpos[rows, cols] = st.qpos[tt, ss]
        final[cols_here] = np.stack([ep.final_obs[i] for i in order])
        for k, v in flags.items():
            v[cols_here] = np.asarray(getattr(ep, k), dtype=bool)[order]
        slot[cols_here] = st.seeds.start + np.asarray(ep.slot)[order]
        first += len(order)
    return Trajectories(
        obs=torch.from_numpy(obs), raw_obs=torch.from_numpy(raw_obs),
        act=torch.from_numpy(act), cost=torch.from_numpy(cost),
        mask=torch.from_numpy(mask), terminated=torch.from_numpy(flags["terminated"]),
        diverged=torch.from_numpy(flags["diverged"]), final_obs=torch.from_numpy(normalize(final)),
        qpos=qpos, time=time, cut=torch.from_numpy(flags["cut"]), slot=torch.from_numpy(slot))


def _run(policy, sim, normalize, seeds: SlotSeeds, H: int, record_qpos: bool,
         stop: threading.Event | None = None, turn: Turn | None = None) -> _Streams:
    """Run slots ``seeds`` on ``sim`` for H steps each (T = H), restarting every
    episode that ends at the next step."""
    task = sim.task
    n, obs_dim, act_dim = sim.n, task.obs_dim, task.act_dim
    T = H
    slots = np.arange(n)
    global_slots = seeds.start + slots
    raw_obs = np.zeros((T, n, obs_dim), np.float32)
    obs = np.zeros((T, n, obs_dim), np.float32)
    act = np.zeros((T, n, act_dim), np.float32)
    cost = np.zeros((T, n))
    running = np.zeros((T, n), dtype=bool)
    step = np.zeros((T, n), dtype=np.intp)
    episode = np.zeros((T, n), dtype=np.intp)
    qpos = np.zeros((T, n, task.model.nq)) if record_qpos else None
    time = np.zeros((T, n))
    episodes = _Episodes()
    actor = SlotActor(policy)
    step_fn = sim.step if turn is None else turn.around(sim.step)

    k = np.zeros(n, dtype=np.intp)  # each slot's episode counter
    h = np.zeros(n, dtype=np.intp)  # the step of each slot's current episode
    length = np.zeros(n, dtype=np.intp)  # running steps of the current episode
    start, rngs = seeds.starts(task, global_slots, k)
    noise = SlotNoise(n, act_dim, H)
    noise.start(slots, rngs)
    state = sim.set_state(start)
    cost_name = _cost_name(task)
    # The task hook being called and the control step of the batch it is at (every
    # slot steps once per batch step), for a fault's message:
    # a hook that raises is the plugin's fault, like one returning the wrong shape.
    hook, at = "observe()", 0
    try:
        o = _observe(task, state, n, obs_dim, 0)
        for t in range(T):
            if stop is not None and stop.is_set():
                break
            if record_qpos:
                qpos[t] = state.qpos
            time[t] = state.time
            raw_obs[t] = o
            normalize(o, out=obs[t])
            step[t], episode[t] = h, k
            eps = torch.from_numpy(noise.at(h))
            a_np = actor(torch.from_numpy(obs[t]), torch.from_numpy(h.astype(np.int64)),
                         eps).numpy()
            act[t] = a_np
            a_np = a_np.astype(np.float64)
            hook = None
            next_state = step_fn(a_np, copy=False)
            hook, at = cost_name, t
            cost[t] = _checked(task.name, task.transition_cost(state, a_np, next_state),
                               (n,), cost_name, t)
            diverged = sim.diverged.copy()  # during this step: its row was good before
            hook = "terminal()"
            d = task.terminal(next_state)
            done = (np.zeros(n, dtype=bool) if d is None
                    else _terminal(task.name, d, n, t)) & ~diverged
            hook = None
            running[t] = ~diverged
            length += ~diverged
            h += 1
            reached = ~diverged & ~done & (h >= H)
            ended = diverged | done | reached
            state = next_state
            if ended.any():
                ids = np.flatnonzero(ended)
                final = np.zeros((len(ids), obs_dim))
                if reached.any():
                    hook, at = "observe()", t + 1
                    final[reached[ids]] = _observe(task, state, n, obs_dim, t + 1)[reached]
                    hook = None
                episodes.add(ids, k[ids], length[ids], done[ids], diverged[ids],
                             np.zeros(len(ids), dtype=bool), final,
                             None if qpos is None else state.qpos[ids], state.time[ids])
                k[ids] += 1
                h[ids] = 0
                length[ids] = 0
                if t + 1 < T:
                    start, rngs = seeds.starts(task, global_slots[ids], k[ids])
                    state = sim.start_episodes(ids, start)
                    noise.start(ids, rngs)
            hook, at = "observe()", t + 1
            o = _observe(task, state, n, obs_dim, t + 1)
    except PluginError:
        raise
    except Exception as exc:
        if hook is None:  # not inside a task hook: not the plugin's fault
            raise
        raise hook_fault(task, hook, at, exc) from None
    if stop is not None and stop.is_set():
        return None  # another lane failed: run_lanes raises its error
    live = np.flatnonzero(length > 0)  # still running at T: cut by the budget
    if len(live):
        episodes.add(live, k[live], length[live], np.zeros(len(live), bool),
                     np.zeros(len(live), bool), np.ones(len(live), bool), o[live],
                     None if qpos is None else state.qpos[live], state.time[live])
    return _Streams(seeds, raw_obs, obs, act, cost, running, step, episode, qpos, time,
                    episodes)
