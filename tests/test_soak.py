"""Soak: many short training runs with random valid configs on the small tasks.

No run may crash, every checkpoint written must load, and resident memory
must not keep growing; and runs killed (SIGKILL, SIGTERM) at random moments and
resumed, maybe killed again, end bit for bit where an uninterrupted run does.
Marked ``slow``, but it runs in CI too, within a wall budget of
``MJRL_SOAK_SECONDS`` (default 30 s) shared by the two tests: as many runs as
fit in each half.
"""

import gc
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from mjrl import checkpoint
from mjrl.config import TrainConfig, to_toml
from mjrl.learner import load_learner
from mjrl.train import Callback, train

BUDGET = float(os.environ.get("MJRL_SOAK_SECONDS", "30"))
GROWTH_LIMIT = 96 * 2**20  # bytes of resident memory the steady state may add


def resident_bytes() -> int:
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE")
    except OSError:  # not Linux: the peak is a (weaker) bound
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def random_config(rng: np.random.Generator, seed: int) -> TrainConfig:
    def sizes():
        return [int(h) for h in rng.integers(1, 17, size=rng.integers(0, 3))]

    optimizer = str(rng.choice(["adam", "sgd", "npg"]))
    return TrainConfig(
        task=str(rng.choice(["pendulum-swingup", "cartpole-swingup"])),
        optimizer=optimizer, lr_schedule=str(rng.choice(["constant", "linear", "cosine"])),
        npg_delta=float(10 ** rng.uniform(-3, -0.5)), npg_cg_iters=int(rng.integers(1, 12)),
        iterations=int(rng.integers(1, 5)), batch_episodes=int(rng.integers(1, 9)),
        horizon=int(rng.integers(1, 40)), discount=[None, 0.0, 0.7, 1.0][int(rng.integers(4))],
        seed=seed, lr=float(10 ** rng.uniform(-4, -1)), hidden=sizes(),
        activation=str(rng.choice(["tanh", "relu", "elu"])),
        init_log_std=float(rng.uniform(-2, 0.5)), normalize_obs=bool(rng.integers(2)),
        normalize_advantages=bool(rng.integers(2)),
        max_grad_norm=0.0 if optimizer == "npg" else float(rng.choice([0.0, 0.5, 10.0])),
        baseline_hidden=sizes(),
        baseline_lr=float(10 ** rng.uniform(-4, -2)), baseline_epochs=int(rng.integers(0, 4)),
        threads=int(rng.integers(1, 3)), eval_episodes=int(rng.integers(1, 4)),
        record_episodes=int(rng.choice([0, 0, 0, 1])), checkpoint_every=int(rng.integers(1, 4)),
    ).validate()


class LoadEveryCheckpoint(Callback):
    def __init__(self):
        self.loaded = []

    def on_checkpoint(self, trainer, path):
        learner = load_learner(path)
        assert learner.iteration == trainer.learner.iteration
        self.loaded.append(learner.iteration)


@pytest.mark.slow
def test_soak_many_short_runs(tmp_path):
    rng = np.random.default_rng(2026)
    runs, growth, start = 0, [], None
    deadline = time.monotonic() + BUDGET / 2
    while time.monotonic() < deadline or runs < 8:
        cfg = random_config(rng, seed=runs)
        run = tmp_path / f"run{runs}"
        hook = LoadEveryCheckpoint()
        result = train(cfg, run, progress=False, callbacks=[hook])
        assert len(result.metrics) == cfg.iterations, cfg
        assert hook.loaded[-1] == cfg.iterations and len(hook.loaded) >= 1
        assert load_learner(run).iteration == cfg.iterations
        assert (run / "episodes.rrd").exists() == bool(cfg.record_episodes)
        shutil.rmtree(run)
        del result, hook
        runs += 1
        gc.collect()
        if runs == 4:  # after warm-up: imports, thread pools and allocator arenas exist
            start = resident_bytes()
        elif runs > 4:
            growth.append(resident_bytes() - start)
    print(f"soak: {runs} runs, resident growth after warm-up {max(growth) / 2**20:.1f} MiB")
    assert runs >= 8
    assert max(growth) < GROWTH_LIMIT, [g // 2**20 for g in growth]


# --- killed and resumed ------------------------------------------------------------------

TIMINGS = ("sample_seconds", "iteration_seconds", "wall_seconds")


def same(a, b, where="checkpoint"):
    """Bit-for-bit equality of nested dicts and lists of tensors and plain data."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{where}[{i}]")
    else:
        assert a == b, (where, a, b)


def metrics(run: Path) -> list[dict]:
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]


def lines(run: Path) -> int:
    try:
        return (run / "metrics.jsonl").read_text().count("\n")
    except FileNotFoundError:
        return 0


def kill_at_random(proc: subprocess.Popen, run: Path, rng: np.random.Generator,
                   iterations: int) -> str | None:
    """Send SIGKILL or SIGTERM at a random moment: after a random number of metrics
    lines (plus a random delay), or at a random time from the start (the imports, the
    run directory's set-up). Returns the signal's name, or None if the run ended first."""
    sig = signal.SIGKILL if rng.random() < 0.5 else signal.SIGTERM
    if rng.random() < 0.75:
        after = int(rng.integers(0, iterations + 1))
        while lines(run) < after and proc.poll() is None:
            time.sleep(0.002)
        time.sleep(float(rng.uniform(0, 0.05)))
    else:
        time.sleep(float(rng.uniform(0, 3.0)))
    if proc.poll() is not None:
        return None
    proc.send_signal(sig)
    return sig.name


@pytest.mark.slow
def test_soak_killed_and_resumed_runs_are_bit_identical(tmp_path):
    rng = np.random.default_rng(2027)
    chains, kills = 0, 0
    deadline = time.monotonic() + BUDGET / 2
    while time.monotonic() < deadline or chains < 2:
        cfg = random_config(rng, seed=chains)
        cfg.iterations = int(rng.integers(3, 9))
        cfg.validate()
        straight = train(cfg, tmp_path / f"straight{chains}", progress=False).run_dir
        (tmp_path / "config.toml").write_text(to_toml(cfg))
        run = tmp_path / f"killed{chains}"
        start = ["train", "--config", str(tmp_path / "config.toml"), "--out", str(run),
                 "--no-progress"]
        argv, attempts = start, 0
        while True:
            err = tmp_path / "err.txt"
            with open(err, "w") as fh:
                proc = subprocess.Popen([sys.executable, "-m", "mjrl.cli", *argv], cwd=tmp_path,
                                        stdout=subprocess.DEVNULL, stderr=fh)
            try:
                sent = (kill_at_random(proc, run, rng, cfg.iterations)
                        if attempts < int(rng.integers(1, 4)) else None)
                code = proc.wait(300)
            finally:
                if proc.poll() is None:
                    proc.kill()
            attempts += 1
            text = err.read_text()
            assert "Traceback" not in text, (argv, sent, text[-3000:])
            if code == 0:
                break
            assert sent is not None and code in (-signal.SIGKILL, -signal.SIGTERM, 143), \
                (argv, sent, code, text[-3000:])
            kills += 1
            argv = (["train", "--resume", str(run), "--no-progress"]
                    if (run / checkpoint.NAME).exists() else [*start, "--overwrite"])
        a, b = checkpoint.load(straight), checkpoint.load(run)
        pa, pb = a.pop("progress"), b.pop("progress")
        same(a, b)
        assert (pa["env_steps"], pa["metrics_lines"]) == (pb["env_steps"], pb["metrics_lines"])
        assert metrics(straight) == metrics(run), cfg
        shutil.rmtree(straight)
        shutil.rmtree(run)
        chains += 1
    print(f"soak: {chains} killed-and-resumed runs, {kills} kills, each bit-identical")
    assert chains >= 2
