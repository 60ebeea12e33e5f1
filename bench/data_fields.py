"""What the MjData fields of ``Task.data_fields`` cost per control step.

For each task (the Ant and Humanoid mirrors by default) the same physics is
stepped by `BatchSim` twice: as the mirror (its ``data_fields``, evaluated
after every control step by `mjrl.physics_data`) and as the same task without
data fields. Both step the same N episodes from the same initial states with
the same actions (uniform in the ctrlrange, held for the frame skip); the
episodes are not reset when they fall. Every repeat times the two back to back,
in alternating order, and the ratio is taken within a repeat; the table shows
the median and [min, max] over repeats of the wall-clock per control step and
of the process CPU time (all threads) per control step.

    python bench/data_fields.py                  # Ant and Humanoid, N = 64, 2 threads
    python bench/data_fields.py --quick          # a smoke test of a few seconds
"""

from __future__ import annotations

import argparse
import inspect
import sys
import time
from pathlib import Path

import numpy as np

from mjrl import registry
from mjrl.sim import BatchSim, available_cores


def without_fields(task):
    """The task's physics with no data fields (observation and cost unused here)."""
    cls = type(task)
    xml = Path(inspect.getfile(cls)).parent / cls.xml  # the MJCF beside the task's module
    bare = type(f"{cls.__name__}WithoutFields", (cls,),
                {"data_fields": (), "name": task.name, "xml": str(xml)})
    return bare()


def time_steps(task, n: int, threads: int, engine: str, steps: int, seed: int):
    """Wall-clock and CPU seconds per control step of ``steps`` BatchSim steps."""
    sim = BatchSim(task, n, nthread=threads, engine=engine)
    try:
        sim.reset(np.random.default_rng(seed))
        low, high = task.action_bounds
        actions = np.random.default_rng(seed + 1).uniform(low, high, (steps, n, task.act_dim))
        sim.step(actions[0])  # first-call allocations outside the timing
        c0, t0 = time.process_time(), time.perf_counter()
        for a in actions[1:]:
            sim.step(a, copy=False)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        sim.close()
    return wall / (steps - 1), cpu / (steps - 1)


def spread(values) -> str:
    v = np.asarray(values, dtype=float)
    return f"{np.median(v):.2f} [{v.min():.2f} .. {v.max():.2f}]"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python bench/data_fields.py",
                                description=__doc__.split("\n")[0])
    p.add_argument("--tasks", default="ant,humanoid")
    p.add_argument("--n", type=int, default=64, help="episodes N (64)")
    p.add_argument("--threads", type=int, default=None, help="simulator threads (the cores)")
    p.add_argument("--steps", type=int, default=200, help="control steps per timing (200)")
    p.add_argument("--repeats", type=int, default=5, help="repeats (5)")
    p.add_argument("--engines", default="rollout,batch")
    p.add_argument("--quick", action="store_true", help="20 steps, 2 repeats")
    args = p.parse_args(argv)
    if args.quick:
        args.steps, args.repeats = 20, 2
    threads = args.threads or available_cores()
    print(f"# data fields: BatchSim step with the mirror's data_fields vs without, N = "
          f"{args.n}, {threads} threads, {args.steps} steps, {args.repeats} repeats\n")
    print("| task | data_fields (stage) | engine | ms per step without | ms per step with | "
          "with / without (wall) | with / without (CPU) |\n|---|---|---|---|---|---|---|")
    for name in args.tasks.split(","):
        task = registry.make(name.strip())
        bare = without_fields(task)
        for engine in args.engines.split(","):
            rows = {"with": [], "without": [], "wall": [], "cpu": []}
            for r in range(args.repeats):
                order = [("with", task), ("without", bare)]
                if r % 2:
                    order.reverse()
                got = {label: time_steps(t, args.n, threads, engine, args.steps, seed=r)
                       for label, t in order}
                rows["with"].append(got["with"][0] * 1e3)
                rows["without"].append(got["without"][0] * 1e3)
                rows["wall"].append(got["with"][0] / got["without"][0])
                rows["cpu"].append(got["with"][1] / got["without"][1])
            fields = ", ".join(task.data_fields)
            print(f"| {task.name} | {fields} ({task.data_stage}) | {engine} | "
                  f"{spread(rows['without'])} | {spread(rows['with'])} | {spread(rows['wall'])} "
                  f"| {spread(rows['cpu'])} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
