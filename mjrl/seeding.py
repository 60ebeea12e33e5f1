"""Per-episode seeds: the run's seed decides every episode, whoever samples it.

Episode e of iteration i draws its initial state and its action noise from its
own stream,

    SeedSequence(seed, spawn_key=(SAMPLE_KEY, i, e)) -> (initial-state rng, noise rng)

so a batch of N episodes is the same whether one process samples all of it or
W Ray actors each sample a share: seeds are split per episode, never per
worker. ``SAMPLE_KEY`` keeps these streams apart from the run's other children
(``SeedSequence(seed).spawn(k)`` uses spawn keys ``(0,) .. (k-1,)``).

The noise of a whole episode, ``eps[h, e] ~ N(0, I)``, is drawn at reset; a
Gaussian policy turns it into an action ``a = mu(o) + sigma * eps``.

Sampled with every slot busy (`mjrl.slots`), the k-th episode that slot s
runs in iteration i has its own stream in the same way,

    SeedSequence(seed, spawn_key=(SLOT_KEY, i, s, k)) -> (initial-state rng, noise rng)

so slot s's episodes depend on nothing but (seed, i, s): not on how many
slots there are, nor on which lane or Ray actor runs the slot (`SlotSeeds`).
A slot's episode draws its noise a block of rows at a time as it reaches them
(`SlotNoise`): the same numbers as the whole draw at reset, for the rows used.
The natural gradient's Fisher-vector products use a random share of the
steps drawn from ``SeedSequence(seed, spawn_key=(FISHER_KEY, i))``
(`fisher_rng`), a function of the iteration, so it needs no checkpointed state.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mjrl.task import State, Task

SAMPLE_KEY = 0x73616D70  # "samp"
SLOT_KEY = 0x736C6F74  # "slot"
FISHER_KEY = 0x66697368  # "fish"


def fisher_rng(seed: int, iteration: int) -> np.random.Generator:
    """The generator of iteration ``iteration``'s Fisher-vector-product rows."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(FISHER_KEY, iteration)))


def children(seed: int, spawn_key: tuple) -> tuple[np.random.Generator, np.random.Generator]:
    """Generators of the two children of ``SeedSequence(seed, spawn_key=spawn_key)``,
    ``(initial-state rng, noise rng)``: what ``spawn(2)`` gives (a child's spawn key is
    its parent's plus its index), built without the parent."""
    return (np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(*spawn_key, 0))),
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(*spawn_key, 1))))


def episode_start(task: Task, sequence: np.random.SeedSequence, horizon: int
                  ) -> tuple[State, np.ndarray]:
    """An episode's initial state (``task.initial_batch(rng, 1)``) and its action noise
    ``[horizon, act_dim]`` float32, from the two children of its own ``sequence``."""
    init, noise = sequence.spawn(2)
    state = task.initial_batch(np.random.default_rng(init), 1)
    eps = np.random.default_rng(noise).standard_normal((horizon, task.act_dim), dtype=np.float32)
    return state, eps


class SlotNoise:
    """The action noise of the episodes running in ``n`` slots, drawn ``block`` rows at
    a time as each episode reaches them.

    A generator's float32 standard normals do not depend on how the draws are split,
    so the rows are exactly those of drawing each episode's ``[horizon, act_dim]`` at
    its start (`episode_start`), for the cost of the rows used: an episode that
    ends after 20 steps draws one block, not ``horizon`` rows.
    """

    def __init__(self, n: int, act_dim: int, horizon: int, block: int = 64):
        self.block = min(block, horizon)
        self._rows = np.empty((n, self.block, act_dim), np.float32)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._slots = np.arange(n)

    def start(self, ids, rngs) -> None:
        """Slots ``ids`` start episodes whose noise comes from ``rngs``."""
        for i, rng in zip(ids, rngs, strict=True):
            self._rngs[i] = rng
            self._rows[i] = rng.standard_normal(self._rows.shape[1:], dtype=np.float32)

    def at(self, h: np.ndarray) -> np.ndarray:
        """Row ``h[s]`` of each slot's episode noise, ``[n, act_dim]`` (``h < horizon``)."""
        j = h % self.block
        for i in np.flatnonzero((j == 0) & (h > 0)):
            self._rows[i] = self._rngs[i].standard_normal(self._rows.shape[1:],
                                                          dtype=np.float32)
        return self._rows[self._slots, j]


def join_states(parts: list[State]) -> State:
    """One `State` of the episodes of ``parts``, in order."""
    if len(parts) == 1:
        return parts[0]
    models = None if parts[0].models is None else [m for p in parts for m in p.models]
    return dataclasses.replace(
        parts[0], models=models,
        fields={k: np.concatenate([p.fields[k] for p in parts]) for k in parts[0].fields},
        **{k: np.concatenate([getattr(p, k) for p in parts])
           for k in ("qpos", "qvel", "act", "sensordata", "time")})


@dataclass(frozen=True)
class EpisodeSeeds:
    """The seeds of episodes ``start .. stop-1`` of iteration ``iteration``."""

    seed: int
    iteration: int
    start: int
    stop: int

    @property
    def n(self) -> int:
        return self.stop - self.start

    def sequences(self) -> list[np.random.SeedSequence]:
        return [np.random.SeedSequence(self.seed, spawn_key=(SAMPLE_KEY, self.iteration, e))
                for e in range(self.start, self.stop)]

    def split(self, shares: int) -> list[EpisodeSeeds]:
        """Contiguous shares of the episodes, sizes differing by at most one."""
        bounds = np.linspace(self.start, self.stop, shares + 1).round().astype(int)
        return [EpisodeSeeds(self.seed, self.iteration, int(a), int(b))
                for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]

    def initial_states(self, task: Task) -> State:
        """Episode e's initial state from ``task.initial_batch(rng_e, 1)``, joined ``[n]``.

        Each episode has its own rng, so its start (and, with the ``randomize``
        task option, its model) does not depend on which others share its batch.
        """
        return join_states([task.initial_batch(np.random.default_rng(ss.spawn(2)[0]), 1)
                            for ss in self.sequences()])

    def noise(self, horizon: int, act_dim: int) -> np.ndarray:
        """Action noise eps ``[H, n, act_dim]`` float32, each episode from its own stream."""
        out = np.empty((horizon, self.n, act_dim), np.float32)
        for j, ss in enumerate(self.sequences()):
            out[:, j] = np.random.default_rng(ss.spawn(2)[1]).standard_normal(
                (horizon, act_dim), dtype=np.float32)
        return out

    def batch_rng(self) -> np.random.Generator:
        """One generator for the whole share, for simulators that reset themselves
        (the gymnasium / dm_control adapters): their starts depend on the split."""
        return np.random.default_rng(np.random.SeedSequence(
            self.seed, spawn_key=(SAMPLE_KEY, self.iteration, self.start, self.stop)))


@dataclass(frozen=True)
class SlotSeeds:
    """The seeds of slots ``start .. stop-1`` of iteration ``iteration`` (`mjrl.slots`):
    the k-th episode of slot s from ``SeedSequence(seed, spawn_key=(SLOT_KEY,
    iteration, s, k))``."""

    seed: int
    iteration: int
    start: int
    stop: int

    @property
    def n(self) -> int:
        return self.stop - self.start

    def sequence(self, slot: int, k: int) -> np.random.SeedSequence:
        """The stream of the k-th episode of slot ``slot`` (a global slot index)."""
        return np.random.SeedSequence(self.seed,
                                      spawn_key=(SLOT_KEY, self.iteration, int(slot), int(k)))

    def episodes(self, task: Task, slots, ks, horizon: int) -> tuple[State, np.ndarray]:
        """The initial states ``[m]`` and noise ``[m, horizon, act_dim]`` of the
        episodes (slots[j], ks[j]) (global slot indices), as `episode_start` gives
        them: `starts` with each episode's noise drawn whole."""
        states, rngs = self.starts(task, slots, ks)
        return states, np.stack([rng.standard_normal((horizon, task.act_dim), dtype=np.float32)
                                 for rng in rngs])

    def starts(self, task: Task, slots, ks) -> tuple[State, list[np.random.Generator]]:
        """The initial states ``[m]`` of the episodes (slots[j], ks[j]) and each one's
        noise generator (for `SlotNoise`), from the children of `sequence`."""
        states, noise = [], []
        for s, k in zip(slots, ks, strict=True):
            init, eps = children(self.seed, (SLOT_KEY, self.iteration, int(s), int(k)))
            states.append(task.initial_batch(init, 1))
            noise.append(eps)
        return join_states(states), noise

    def sub(self, lo: int, hi: int) -> SlotSeeds:
        """Slots lo..hi of this share (indices relative to ``start``)."""
        return SlotSeeds(self.seed, self.iteration, self.start + lo, self.start + hi)

    def split(self, shares: int) -> list[SlotSeeds]:
        """Contiguous shares of the slots, sizes differing by at most one."""
        bounds = np.linspace(self.start, self.stop, shares + 1).round().astype(int)
        return [SlotSeeds(self.seed, self.iteration, int(a), int(b))
                for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]
