"""Where one training batch's sampling time goes: cProfile of one `sample` call.

Builds a task's learner from its tuned defaults (as ``mjrl train <task>``), samples one
batch to warm up, then profiles the next batch and prints the functions by their own
time. With ``--threads 1`` (the default) the whole batch runs in the profiled thread;
with more, the lanes' threads are not profiled.

    python bench/profile_sampling.py --task hopper
    python bench/profile_sampling.py --task half-cheetah --top 30
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys

from mjrl.config import for_task
from mjrl.errors import user_error_exit
from mjrl.learner import build
from mjrl.samplers import make_sampler
from mjrl.seeding import EpisodeSeeds, SlotSeeds


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench/profile_sampling.py",
                                description=__doc__.split("\n")[0])
    p.add_argument("--task", default="hopper", help="task (default: hopper)")
    p.add_argument("--threads", type=int, default=1, help="simulator threads (default: 1)")
    p.add_argument("--top", type=int, default=20, help="functions shown (default: 20)")
    args = p.parse_args(argv)
    cfg = for_task(args.task, threads=args.threads).validate()
    learner = build(cfg)
    sampler = make_sampler(cfg, learner.task, learner.policy, learner.normalizer,
                           threads=args.threads)
    share = SlotSeeds if learner.sampling == "slots" else EpisodeSeeds
    sampler.sample(learner.policy, learner.normalizer, share(cfg.seed, 0, 0, cfg.batch_episodes),
                   learner.horizon)
    profile = cProfile.Profile()
    profile.enable()
    traj = sampler.sample(learner.policy, learner.normalizer,
                          share(cfg.seed, 1, 0, cfg.batch_episodes), learner.horizon)
    profile.disable()
    print(f"{args.task}: sampling {learner.sampling}, {cfg.batch_episodes} x "
          f"{learner.horizon} steps, {traj.n} episodes, {traj.env_steps} env steps")
    pstats.Stats(profile).sort_stats("tottime").print_stats(args.top)
    return 0


if __name__ == "__main__":
    sys.exit(user_error_exit("profile_sampling", main))
