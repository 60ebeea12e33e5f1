"""The training loop: sample, estimate, update, log, checkpoint.

``train(config)`` is the Python API used by the ``mjrl train`` command::

    import mjrl
    result = mjrl.train(mjrl.TrainConfig(task="pendulum-swingup", iterations=50))
    print(result.metrics[-1]["cost_mean"])
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import torch

from mjrl import checkpoint, registry
from mjrl.config import TrainConfig, to_toml
from mjrl.errors import CheckpointError, ConfigError, RunDirError, TrainingError
from mjrl.estimators import Baseline, explained_variance, make_baseline, normalize, psi
from mjrl.normalizer import ObsNormalizer
from mjrl.policies import GaussianPolicy, make_policy
from mjrl.reinforce import make_optimizer, update
from mjrl.rollout import sample
from mjrl.samplers import make_sampler
from mjrl.seeding import EpisodeSeeds
from mjrl.sim import available_cores

MAX_SKIPPED_UPDATES = 5


@dataclass
class Learner:
    """Everything that learns, plus the random state: what a checkpoint holds."""

    config: TrainConfig
    task: object
    policy: GaussianPolicy
    baseline: Baseline
    normalizer: ObsNormalizer
    optimizer: torch.optim.Optimizer
    rng: np.random.Generator  # initial states
    action_gen: torch.Generator  # action noise
    fit_gen: torch.Generator  # baseline minibatches
    iteration: int = 0

    @property
    def horizon(self) -> int:
        return self.config.horizon or self.task.horizon

    @property
    def discount(self) -> float:
        return self.task.discount if self.config.discount < 0 else self.config.discount

    def state_dict(self) -> dict:
        return {
            "config": to_toml(self.config),
            "task": self.task.name,
            "obs_dim": self.task.obs_dim,
            "act_dim": self.task.act_dim,
            "iteration": self.iteration,
            "policy": self.policy.state_dict(),
            "baseline": self.baseline.state_dict(),
            "baseline_optimizer": _optimizer_state(self.baseline),
            "normalizer": self.normalizer.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "rng": json.dumps(self.rng.bit_generator.state),
            "action_gen": self.action_gen.get_state(),
            "fit_gen": self.fit_gen.get_state(),
        }

    def load_state_dict(self, sd: dict) -> None:
        if (sd.get("obs_dim"), sd.get("act_dim")) != (self.task.obs_dim, self.task.act_dim):
            raise CheckpointError(
                f"checkpoint is for observation/action sizes {sd.get('obs_dim')}/"
                f"{sd.get('act_dim')} but task {self.task.name!r} has "
                f"{self.task.obs_dim}/{self.task.act_dim}"
            )
        self.policy.load_state_dict(sd["policy"])
        self.baseline.load_state_dict(sd["baseline"])
        if hasattr(self.baseline, "optimizer"):
            self.baseline.optimizer.load_state_dict(sd["baseline_optimizer"])
        self.normalizer.load_state_dict(sd["normalizer"])
        self.optimizer.load_state_dict(sd["optimizer"])
        self.rng.bit_generator.state = json.loads(sd["rng"])
        self.action_gen.set_state(sd["action_gen"])
        self.fit_gen.set_state(sd["fit_gen"])
        self.iteration = int(sd["iteration"])


def build(config: TrainConfig) -> Learner:
    """Construct task, policy, baseline, normalizer and generators from ``config``."""
    config.validate()
    task = registry.make(config.task, task_file=config.task_file or None,
                         options=config.task_options)
    seeds = np.random.SeedSequence(config.seed).spawn(4)
    torch.manual_seed(int(seeds[0].generate_state(1)[0]))
    horizon = config.horizon or task.horizon
    discount = task.discount if config.discount < 0 else config.discount
    if (config.estimator == "total" and config.discount_from == "step"
            and discount ** (horizon - 1) < 1e-12):
        raise ConfigError(
            f"estimator total with discount_from step weights step h by gamma^-h, which "
            f"reaches {discount:g}^-{horizon - 1} here; use --discount-from start, "
            "a discount closer to 1 or a shorter horizon")

    def gen(s):
        return torch.Generator().manual_seed(int(s.generate_state(1)[0]))

    fit_gen = gen(seeds[3])
    policy = make_policy(config.policy, task.obs_dim, task.act_dim, horizon,
                         hidden=tuple(config.hidden), activation=config.activation,
                         init_log_std=config.init_log_std, min_log_std=config.min_log_std,
                         max_log_std=config.max_log_std,
                         state_dependent_std=config.state_dependent_std,
                         rnn_size=config.rnn_size)
    baseline = make_baseline(config.baseline, task.obs_dim, horizon, discount,
                             hidden=tuple(config.baseline_hidden), lr=config.baseline_lr,
                             epochs=config.baseline_epochs, reg=config.baseline_reg,
                             generator=fit_gen)
    normalizer = ObsNormalizer(task.obs_dim, enabled=config.normalize_obs)
    optimizer = make_optimizer(config.optimizer, policy.parameters(), config.lr)
    return Learner(config, task, policy, baseline, normalizer, optimizer,
                   np.random.default_rng(seeds[1]), gen(seeds[2]), fit_gen)


def _optimizer_state(baseline) -> dict:
    return baseline.optimizer.state_dict() if hasattr(baseline, "optimizer") else {}


def load_learner(path: str | Path) -> Learner:
    """Rebuild a `Learner` from a checkpoint file or run directory."""
    from mjrl.config import TrainConfig as _TC

    payload = checkpoint.load(path)
    import tomllib

    cfg = _TC().with_overrides(tomllib.loads(payload["config"])["train"], origin=str(path))
    learner = build(cfg)
    learner.load_state_dict(payload)
    return learner


def iteration_step(learner: Learner, sampler) -> dict:
    """One REINFORCE iteration; returns its metrics.

    ``sampler`` is a `mjrl.samplers` sampler (local or Ray); episode e of this
    iteration is seeded by (seed, iteration, e), whichever backend samples it.
    """
    cfg = learner.config
    t0 = time.perf_counter()
    seeds = EpisodeSeeds(cfg.seed, learner.iteration, 0, cfg.batch_episodes)
    traj = sampler.sample(learner.policy, learner.normalizer, seeds, learner.horizon)
    t_sample = time.perf_counter() - t0
    # Finite-horizon objective: nothing is owed after step H (truncation), nor
    # after a termination. Psi_h is the chosen form's weight of the score at h.
    baseline = learner.baseline.predict(traj)
    weights = psi(traj.cost, traj.mask, learner.discount, cfg.estimator, cfg.discount_from,
                  baseline=baseline, gae_lambda=cfg.gae_lambda, terminated=traj.terminated)
    if cfg.normalize_advantages and cfg.estimator == "advantage":
        weights = normalize(weights, traj.mask)
    stats = update(learner.policy, learner.optimizer, traj, weights, cfg.max_grad_norm or None)
    ctg = learner.baseline.targets(traj)
    ev = explained_variance(baseline, ctg, traj.mask)
    learner.baseline.fit(traj, ctg)
    learner.normalizer.update(traj.raw_obs[traj.mask.bool()].numpy())
    learner.iteration += 1
    ep_cost = traj.episode_cost
    score = learner.task.benchmark_score(ep_cost.double().numpy(), traj.mask.sum(0).numpy())
    return {
        "iteration": learner.iteration,
        "cost_mean": float(ep_cost.mean()),
        "cost_min": float(ep_cost.min()),
        "cost_max": float(ep_cost.max()),
        **({} if score is None else {"score_mean": float(np.mean(score))}),
        "episode_length": float(traj.mask.sum(0).mean()),
        "env_steps_iter": traj.env_steps,
        "diverged": int(traj.diverged.sum()),
        "terminated": int(traj.terminated.sum()),
        "loss": stats["loss"],
        "grad_norm": stats["grad_norm"],
        "skipped_update": stats["skipped"],
        "log_std_mean": learner.policy.mean_log_std(traj.obs),
        "explained_variance": ev,
        "sample_seconds": t_sample,
        "iteration_seconds": time.perf_counter() - t0,
        **getattr(sampler, "last", {}),  # Ray: workers, restarts, transfer bytes, timings
    }


@torch.no_grad()
def evaluate(learner: Learner, episodes: int, seed: int = 12345, deterministic: bool = True,
             threads: int | None = None):
    """Run the (deterministic) policy for ``episodes``; returns the trajectories."""
    sim = learner.task.make_sim(episodes, nthread=threads)
    try:
        return sample(learner.policy, sim, learner.normalizer, np.random.default_rng(seed),
                      torch.Generator().manual_seed(seed), deterministic=deterministic,
                      horizon=learner.horizon)
    finally:
        sim.close()


@dataclass
class TrainResult:
    run_dir: Path
    config: TrainConfig
    metrics: list[dict] = field(default_factory=list)
    eval_cost_mean: float = math.nan
    eval_cost_std: float = math.nan
    learner: Learner | None = None


def default_run_dir(task: str) -> Path:
    return Path("runs") / f"{task}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


def prepare_run_dir(run_dir: Path, overwrite: bool) -> Path:
    run_dir = Path(run_dir)
    if run_dir.exists() and any(run_dir.iterdir()) and not overwrite:
        raise RunDirError(
            f"run directory {run_dir} already exists; pass --overwrite to replace it "
            "or choose another --out"
        )
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise RunDirError(f"run directory {run_dir} is not writable: {exc.strerror}") from None
    for name in ("metrics.jsonl", "checkpoint.pt", "episodes.rrd"):
        (run_dir / name).unlink(missing_ok=True)
    return run_dir


def train(config: TrainConfig, run_dir: str | Path | None = None, *, overwrite: bool = False,
          progress: bool = True) -> TrainResult:
    """Train a Gaussian policy with REINFORCE (by default with a learned MLP baseline).

    Writes ``config.toml``, ``metrics.jsonl``, ``checkpoint.pt`` and
    ``episodes.rrd`` into ``run_dir`` (default ``runs/<task>-<timestamp>``).
    """
    learner = build(config)
    run_dir = prepare_run_dir(Path(run_dir or default_run_dir(config.task)), overwrite)
    (run_dir / "config.toml").write_text(to_toml(config))
    threads = config.threads or available_cores()
    torch.set_num_threads(1)  # the simulator's threads own the cores
    sim = make_sampler(config, learner.task, learner.policy, learner.normalizer, threads)
    result = TrainResult(run_dir, config, learner=learner)
    bar = _progress(config.iterations, progress)
    from viz.recorder import RunRecorder

    # Keeps episodes.rrd complete at all times; call recorder.close() on interruption.
    recorder = RunRecorder(run_dir / "episodes.rrd", learner, every=config.record_every,
                           episodes=config.record_episodes, threads=threads)
    env_steps, skipped = 0, 0
    t_start = time.perf_counter()
    try:
        with open(run_dir / "metrics.jsonl", "a") as log:
            while learner.iteration < config.iterations:
                m = iteration_step(learner, sim)
                env_steps += m["env_steps_iter"]
                m["env_steps"] = env_steps
                m["wall_seconds"] = time.perf_counter() - t_start
                skipped = skipped + 1 if m["skipped_update"] else 0
                result.metrics.append(m)
                log.write(json.dumps(m) + "\n")
                log.flush()
                recorder.on_iteration(m)
                bar.set_postfix_str(_postfix(result.metrics), refresh=False)
                bar.update(1)
                if skipped >= MAX_SKIPPED_UPDATES:
                    raise TrainingError(
                        f"{skipped} consecutive updates had a non-finite loss or gradient; "
                        f"stopping. The last good checkpoint is {run_dir / 'checkpoint.pt'}; "
                        "try a lower --lr or --max-grad-norm"
                    )
                if skipped == 0 and learner.iteration % config.checkpoint_every == 0:
                    checkpoint.save(run_dir / "checkpoint.pt", learner.state_dict())
        checkpoint.save(run_dir / "checkpoint.pt", learner.state_dict())
    finally:
        bar.close()
        sim.close()
        recorder.flush()
    ev = evaluate(learner, config.eval_episodes, threads=threads)
    result.eval_cost_mean = float(ev.episode_cost.mean())
    result.eval_cost_std = float(ev.episode_cost.std(unbiased=False))
    recorder.record_policy(learner)  # the final policy, always
    recorder.close()
    return result


def _progress(total: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="train", unit="it", disable=not enabled, dynamic_ncols=True)


def _postfix(metrics: list[dict]) -> str:
    m = metrics[-1]
    text = f"steps {m['env_steps']:,} cost {m['cost_mean']:.2f}"
    if len(metrics) > 1:
        k = min(10, len(metrics) - 1)
        delta = m["cost_mean"] - metrics[-1 - k]["cost_mean"]
        arrow = "↓" if delta < 0 else "↑" if delta > 0 else "→"
        text += f" trend {arrow}{abs(delta):.2f}/{k}it"
    if m["diverged"]:
        text += f" diverged {m['diverged']}"
    return text
