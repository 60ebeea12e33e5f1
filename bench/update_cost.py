"""CPU time of one iteration's update on one batch: the npg step and the baseline fit.

Samples one batch of the task's tuned defaults (iteration 0, a fresh policy), then
times ``npg_update`` and the baseline's ``fit`` on copies of the learner's modules,
``--repeats`` times, in CPU seconds of the calling thread (``time.thread_time``;
torch on one thread), which other processes on shared cores disturb far less than
wall-clock. Prints the batch's env steps and episodes, and CPU µs per env step.

    python bench/update_cost.py --task half-cheetah
    python bench/update_cost.py --task hopper --fisher-fraction 1.0
"""

from __future__ import annotations

import argparse
import copy
import time

import torch

from mjrl.config import for_task
from mjrl.estimators import normalize, psi
from mjrl.learner import build
from mjrl.reinforce import npg_update
from mjrl.samplers import LocalSampler
from mjrl.seeding import EpisodeSeeds, SlotSeeds, fisher_rng


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="half-cheetah")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=2, help="simulator threads for the batch")
    p.add_argument("--sampling", default="auto", choices=("auto", "episodes", "slots"))
    p.add_argument("--fisher-fraction", type=float, default=None,
                   help="npg_fisher_fraction (default: the task's tuned value)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    overrides = {"threads": args.threads, "sampling": args.sampling, "optimizer": "npg"}
    if args.fisher_fraction is not None:
        overrides["npg_fisher_fraction"] = args.fisher_fraction
    learner = build(for_task(args.task, **overrides))
    cfg = learner.config
    share = SlotSeeds if learner.sampling == "slots" else EpisodeSeeds
    sampler = LocalSampler(learner.task, cfg.batch_episodes, threads=args.threads)
    try:
        traj = sampler.sample(learner.policy, learner.normalizer,
                              share(cfg.seed, 0, 0, cfg.batch_episodes), learner.horizon)
    finally:
        sampler.close()
    cut = traj.cut if traj.cut is not None and bool(traj.cut.any()) else None
    owed = None if cut is None else learner.baseline.final_values(traj)
    weights = normalize(psi(traj.cost, traj.mask, learner.discount, cfg.estimator,
                            cfg.discount_from, baseline=learner.baseline.predict(traj),
                            gae_lambda=cfg.gae_lambda, bootstrap=owed,
                            terminated=traj.terminated, truncated=cut), traj.mask)
    targets = learner.baseline.targets(traj, owed, cut)
    out = {"npg": [], "fit": []}
    for _ in range(args.repeats):
        policy = copy.deepcopy(learner.policy)
        t = time.thread_time()
        npg_update(policy, learner.optimizer, traj, weights, fisher_rng(cfg.seed, 0))
        out["npg"].append(time.thread_time() - t)
        baseline = copy.deepcopy(learner.baseline)
        t = time.thread_time()
        baseline.fit(traj, targets)
        out["fit"].append(time.thread_time() - t)
    n = traj.env_steps
    print(f"{args.task}: {n:,} env steps in {traj.n} episodes ({learner.sampling}), "
          f"npg_fisher_fraction {cfg.npg_fisher_fraction}")
    for k, v in out.items():
        per = ", ".join(f"{x:.3f}" for x in v)
        print(f"  {k}: CPU s {per}; median {sorted(v)[len(v) // 2] / n * 1e6:.1f} µs per env step")
    return out


if __name__ == "__main__":
    main()
