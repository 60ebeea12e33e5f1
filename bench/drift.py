"""How far the batched sampler drifts from mj_step on one MjData over long horizons.

From the same initial states and the same (open-loop, random) actions, each
engine of BatchSim is stepped control step by control step and compared with a
single ``MjData`` per episode stepped by ``mj_step``, which carries the
constraint solver's warm start (``qacc_warmstart``) from step to step.

Also measured: ``mujoco.rollout`` given the reference's exact warm start at
every control step (``initial_warmstart``, read from the reference MjData; the
rollout output has no warm start to carry, since its state is
``mjSTATE_FULLPHYSICS``, which excludes ``mjSTATE_WARMSTART``), to show that
the warm start is the whole difference.

    python bench/drift.py [--n 16] [--horizon 1000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

sys.path.insert(0, str(Path(__file__).parent))
from throughput import bench_task  # noqa: E402

from mjrl.sim import BatchSim  # noqa: E402

CHECKPOINTS = (1, 10, 50, 100, 200, 500, 1000)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=16, help="episodes")
    p.add_argument("--horizon", type=int, default=1000, help="control steps")
    p.add_argument("--task", default="half-cheetah", help="half-cheetah or cartpole")
    args = p.parse_args(argv)
    task = bench_task(args.task)
    m, fs, n, H = task.model, task.frame_skip, args.n, args.horizon
    rng = np.random.default_rng(0)
    state = task.initial_batch(rng, n)
    actions = rng.uniform(-1, 1, (H, n, m.nu))

    # reference: one MjData per episode, and its warm start before every control step
    ref = np.zeros((H, n, m.nq + m.nv))
    warm = np.zeros((H, n, m.nv))
    for i in range(n):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = state.qpos[i], state.qvel[i]
        for h in range(H):
            warm[h, i] = d.qacc_warmstart
            d.ctrl[:] = actions[h, i]
            mujoco.mj_step(m, d, nstep=fs)
            ref[h, i] = np.concatenate([d.qpos, d.qvel])

    runs = {}
    for engine in ("rollout", "batch"):
        sim = BatchSim(task, n, nthread=2, engine=engine)
        sim.set_state(state)
        out = np.zeros_like(ref)
        for h in range(H):
            s = sim.step(actions[h])
            out[h] = np.concatenate([s.qpos, s.qvel], axis=1)
        runs[f"BatchSim engine={engine}"] = out
        sim.close()

    # rollout with the exact warm start handed in at every call
    nstate = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    x = np.zeros((n, nstate))
    x[:, 1:1 + m.nq], x[:, 1 + m.nq:1 + m.nq + m.nv] = state.qpos, state.qvel
    out = np.zeros_like(ref)
    datas = [mujoco.MjData(m) for _ in range(2)]
    with rollout.Rollout(nthread=2) as pool:
        for h in range(H):
            ctrl = np.repeat(actions[h][:, None, :], fs, axis=1)
            st, _ = pool.rollout([m] * n, datas, x, ctrl, initial_warmstart=warm[h])
            x = st[:, -1].copy()
            out[h] = x[:, 1:1 + m.nq + m.nv]
    runs["rollout + exact initial_warmstart"] = out

    print(f"# drift from mj_step on one MjData: {task.name}, {n} episodes, random actions "
          f"U(-1, 1), mujoco {mujoco.__version__} ({time.strftime('%Y-%m-%d')})\n")
    cps = [c for c in CHECKPOINTS if c <= H]
    print("| engine | " + " | ".join(f"step {c}" for c in cps) + " |")
    print("|---|" + "---|" * len(cps))
    for name, out in runs.items():
        err = np.abs(out - ref).max(axis=(1, 2))
        print(f"| {name} | " + " | ".join(f"{err[c - 1]:.1e}" for c in cps) + " |")
    print("\nmax |difference| over episodes and (qpos, qvel) after each control step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
