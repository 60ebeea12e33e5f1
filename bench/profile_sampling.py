"""Where one training batch's sampling time goes: cProfile of one `sample` call.

Builds a task's learner from its tuned defaults (as ``mjrl train <task>``), samples one
batch to warm up, then profiles the next batch and prints the functions by their own
time. With ``--threads 1`` (the default) the whole batch runs in the profiled thread;
with more, the lanes' threads are not profiled.

    python bench/profile_sampling.py --task hopper
    python bench/profile_sampling.py --task half-cheetah --top 30

``--cpu-time R`` times R more batches instead (``time.process_time``, no profiler) and
prints the CPU microseconds per env step of each: with one thread, the cost of the
sampling code itself, less sensitive to a busy machine than wall-clock rates.

    python bench/profile_sampling.py --task humanoid --batch-episodes 64 --cpu-time 3
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time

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
    p.add_argument("--batch-episodes", type=int, default=0,
                   help="episodes (or slots) per batch; 0 = the task's tuned default")
    p.add_argument("--cpu-time", type=int, default=0, metavar="R",
                   help="time R batches (CPU us per env step) instead of profiling one")
    args = p.parse_args(argv)
    if args.cpu_time < 0 or args.batch_episodes < 0:
        p.error("--cpu-time and --batch-episodes must be >= 0")
    overrides = {"batch_episodes": args.batch_episodes} if args.batch_episodes else {}
    cfg = for_task(args.task, threads=args.threads, **overrides).validate()
    learner = build(cfg)
    sampler = make_sampler(cfg, learner.task, learner.policy, learner.normalizer,
                           threads=args.threads)
    share = SlotSeeds if learner.sampling == "slots" else EpisodeSeeds
    sampler.sample(learner.policy, learner.normalizer, share(cfg.seed, 0, 0, cfg.batch_episodes),
                   learner.horizon)
    if args.cpu_time:
        for r in range(args.cpu_time):
            start = time.process_time()
            traj = sampler.sample(learner.policy, learner.normalizer,
                                  share(cfg.seed, 1 + r, 0, cfg.batch_episodes), learner.horizon)
            cpu = time.process_time() - start
            print(f"{args.task}: batch {r + 1}, {traj.n} episodes, {traj.env_steps} env steps: "
                  f"{cpu / traj.env_steps * 1e6:.1f} CPU us per env step")
        return 0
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
