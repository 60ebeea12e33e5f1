"""Where an iteration's N episodes are sampled: in this process, or on Ray.

A sampler has one method, ``sample(policy, normalizer, seeds, horizon) ->
Trajectories``, and ``close()``. Every sampler draws episode e's initial state
and action noise from the per-episode seeds of `mjrl.seeding` (`EpisodeSeeds`
for whole episodes, `SlotSeeds` for slots kept busy, `mjrl.slots`), so the
`LocalSampler` and the Ray sampler (`mjrl.distributed.RaySampler`, any number
of workers) return the same trajectories, bit for bit.
"""

from __future__ import annotations

from mjrl.normalizer import ObsNormalizer
from mjrl.seeding import EpisodeSeeds, SlotSeeds
from mjrl.sim import make_sim
from mjrl.slots import sample_share
from mjrl.trajectories import Trajectories

BACKENDS = ("local", "ray")
# How an iteration samples: whole episodes of H steps, or S slots kept busy for H
# steps each (`mjrl.slots`); "auto" keeps the slots busy for tasks that terminate.
SAMPLING = ("auto", "episodes", "slots")


class LocalSampler:
    """All N episodes in this process, on one `BatchSim` with ``threads`` threads."""

    def __init__(self, task, n: int, threads: int | None = None):
        self.task, self.n = task, int(n)
        self.sim = make_sim(task, self.n, nthread=threads)
        self.last: dict = {}

    def sample(self, policy, normalizer: ObsNormalizer, seeds: EpisodeSeeds | SlotSeeds,
               horizon: int) -> Trajectories:
        return sample_share(policy, self.sim, normalizer, seeds, horizon)

    def close(self) -> None:
        self.sim.close()


def make_sampler(config, task, policy, normalizer, threads: int | None = None):
    """The sampler ``config.backend`` names (one of `BACKENDS`)."""
    if config.backend == "ray":
        from mjrl.distributed import RaySampler

        return RaySampler(task, config.batch_episodes, policy, normalizer,
                          workers=config.workers, address=config.address or None,
                          task_file=config.task_file or None, task_options=config.task_options)
    return LocalSampler(task, config.batch_episodes, threads=threads)
