"""A fingerprint of MuJoCo's arithmetic: does a new mujoco release step the same physics?

Each model is stepped ``--steps`` times by ``mj_step`` from its reference pose under
seeded uniform random controls; the printed digest hashes every step's qpos and qvel
bytes and the final ``cfrc_ext`` (after ``mj_rnePostConstraint``). Two installs that
print the same digests computed the same trajectories bit for bit, so a seeded
training run gives the same numbers on both (given the same CPU, torch and numpy).
Run it under each install and compare::

    python bench/physics_fingerprint.py
    PYTHONPATH=/tmp/mj-old python bench/physics_fingerprint.py   # pip install --target

The models span contacts (humanoid, ant, hopper, dm_control walker), joint limits
(swimmer) and a frictionless arm (dm_control finger).
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

import mujoco
import numpy as np

TASKS = Path(__file__).resolve().parent.parent / "tasks"
MODELS = ["humanoid.xml", "ant.xml", "hopper.xml", "swimmer.xml", "dmc/walker.xml",
          "dmc/finger.xml", "dmc/cheetah.xml"]


def fingerprint(path: Path, steps: int) -> tuple[str, int]:
    """(sha256 digest prefix, contacts at the end) of one seeded random-control run."""
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    digest = hashlib.sha256()
    for _ in range(steps):
        data.ctrl[:] = rng.uniform(-1.0, 1.0, model.nu)
        mujoco.mj_step(model, data)
        digest.update(data.qpos.tobytes())
        digest.update(data.qvel.tobytes())
    mujoco.mj_rnePostConstraint(model, data)
    digest.update(data.cfrc_ext.tobytes())
    return digest.hexdigest()[:16], int(data.ncon)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="mj_step calls per model "
                        "(default: 3000)")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error("--steps must be at least 1")
    print(f"mujoco {mujoco.__version__}, {args.steps} steps per model")
    print(f"{'model':<18} {'digest':<16} contacts")
    for name in MODELS:
        digest, ncon = fingerprint(TASKS / name, args.steps)
        print(f"{name:<18} {digest:<16} {ncon}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
