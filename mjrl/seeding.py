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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjrl.task import State, Task, forward_states

SAMPLE_KEY = 0x73616D70  # "samp"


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

    def draw(self, task: Task, horizon: int) -> tuple[State, np.ndarray]:
        """Initial states ``[n]`` and action noise ``eps [H, n, act_dim]`` float32.

        Each episode calls ``task.initial_state(rng_e, 1)`` with its own rng,
        so episode e's start does not depend on which others share its batch.
        """
        qpos, qvel, noise = [], [], np.empty((horizon, self.n, task.act_dim), np.float32)
        for j, ss in enumerate(self.sequences()):
            init_ss, noise_ss = ss.spawn(2)
            q, v = task.initial_state(np.random.default_rng(init_ss), 1)
            qpos.append(np.asarray(q, dtype=np.float64).reshape(1, -1))
            qvel.append(np.asarray(v, dtype=np.float64).reshape(1, -1))
            noise[:, j] = np.random.default_rng(noise_ss).standard_normal(
                (horizon, task.act_dim), dtype=np.float32)
        state = forward_states(task.model, np.concatenate(qpos), np.concatenate(qvel), step=0)
        return state, noise
