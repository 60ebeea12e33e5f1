"""The learner and one iteration: what a checkpoint holds, and how it learns.

`build(config)` makes a `Learner` (task, policy, baseline, observation
normalizer, update rule and generators) from a `TrainConfig`;
`iteration_step` runs one policy-gradient iteration on it: sample, estimate Psi,
update the policy, fit the baseline. `evaluate` runs the deterministic policy.
`load_learner` rebuilds a learner from a checkpoint. The training loop around
them (checkpoints, signals, callbacks) is `mjrl.train`.

An iteration samples whole episodes, or keeps S slots busy for H steps each
(`mjrl.slots`, ``sampling``; the default for tasks that terminate), in which
case each slot's last episode is cut by the budget and the baseline's value
of the state after the cut is owed there (`Baseline.final_values`).

The baseline's fit may run beside the next iteration's sampling
(``fit_beside_sampling``, which `mjrl.train.Trainer` turns on): the fit of
batch i is read first by the predictions on batch i + 1, after it is
sampled, and the sampler reads only the policy and the normalizer, which
are final before the fit starts. It runs on one persistent thread with the
update's torch thread count and is joined before the next prediction and
before any `Learner.state_dict`, so the numbers, checkpoints and resumes are
bit for bit those of the sequential fit; an error in the fit is raised at
the join.
"""

from __future__ import annotations

import copy
import time
import tomllib
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from mjrl import checkpoint, registry
from mjrl.actors import supports_slots
from mjrl.baselines import Baseline, make_baseline
from mjrl.config import BEFORE_OPTIONS, TrainConfig, to_toml
from mjrl.errors import CheckpointError, ConfigError
from mjrl.estimators import explained_variance, normalize, psi
from mjrl.normalizer import ObsNormalizer
from mjrl.policies import GaussianPolicy, make_policy
from mjrl.reinforce import (
    NPGSettings,
    finite_update,
    make_optimizer,
    npg_update,
    set_step_size,
    step_size_factor,
    update,
)
from mjrl.rollout import sample
from mjrl.seeding import EpisodeSeeds, SlotSeeds, fisher_rng
from mjrl.sim import available_cores, make_sim


@dataclass
class Learner:
    """Everything that learns, plus the random state: what a checkpoint holds."""

    config: TrainConfig
    task: object
    policy: GaussianPolicy
    baseline: Baseline
    normalizer: ObsNormalizer
    optimizer: torch.optim.Optimizer | NPGSettings
    fit_gen: torch.Generator  # baseline minibatches
    iteration: int = 0
    sampling: str = "episodes"  # how iterations sample: "episodes" or "slots"
    fit_beside_sampling: bool = False  # see the module docstring
    _fits: ThreadPoolExecutor | None = field(default=None, repr=False)
    _pending_fit: Future | None = field(default=None, repr=False)

    @property
    def horizon(self) -> int:
        return self.config.horizon or self.task.horizon

    @property
    def discount(self) -> float:
        return self.task.discount if self.config.discount is None else self.config.discount

    def fit_baseline(self, traj, targets: torch.Tensor) -> None:
        """Fit the baseline on ``traj``: now, or with ``fit_beside_sampling`` on the fit
        thread, joined by `join_fit`."""
        self.join_fit()
        if not self.fit_beside_sampling:
            self.baseline.fit(traj, targets)
            return
        if self._fits is None:
            threads = self.config.update_threads or available_cores()
            self._fits = ThreadPoolExecutor(1, thread_name_prefix="mjrl-fit",
                                            initializer=torch.set_num_threads,
                                            initargs=(threads,))
        self._pending_fit = self._fits.submit(self.baseline.fit, traj, targets)

    def join_fit(self) -> None:
        """Wait for a fit running beside sampling; its error, if any, is raised here."""
        pending, self._pending_fit = self._pending_fit, None
        if pending is not None:
            pending.result()

    def close(self) -> None:
        """Stop the fit thread (after the fit it runs, whose error is dropped: call
        `join_fit` first to see it)."""
        if self._fits is not None:
            self._fits.shutdown(wait=True)
            self._fits = None
        self._pending_fit = None

    def state_dict(self) -> dict:
        self.join_fit()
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
            "fit_gen": self.fit_gen.get_state(),
            # Nothing in the loop draws from torch's global generator; it is saved
            # so that resume stays exact if something does.
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, sd: dict) -> None:
        if (sd.get("obs_dim"), sd.get("act_dim")) != (self.task.obs_dim, self.task.act_dim):
            raise CheckpointError(
                f"checkpoint is for task {sd.get('task')!r} with observation/action sizes "
                f"{sd.get('obs_dim')}/{sd.get('act_dim')}, but task {self.task.name!r} now has "
                f"{self.task.obs_dim}/{self.task.act_dim}: the task changed since training; "
                "retrain, or use the task version the checkpoint was trained on"
            )
        try:
            self.policy.load_state_dict(sd["policy"])
            self.baseline.load_state_dict(sd["baseline"])
            if hasattr(self.baseline, "optimizer"):
                self.baseline.optimizer.load_state_dict(sd["baseline_optimizer"])
            self.normalizer.load_state_dict(sd["normalizer"])
            self.optimizer.load_state_dict(sd["optimizer"])
            self.fit_gen.set_state(sd["fit_gen"])
            if "torch_rng" in sd:
                torch.set_rng_state(sd["torch_rng"])
            self.iteration = int(sd["iteration"])
        except (KeyError, RuntimeError, ValueError, TypeError) as exc:
            what = f"missing {exc}" if isinstance(exc, KeyError) else " ".join(str(exc).split())
            raise CheckpointError(
                f"checkpoint does not fit the model it describes ({what[:200]}); it is damaged "
                "or from an incompatible mjrl: retrain, or resume from an intact copy"
            ) from None


@dataclass
class PolicySnapshot:
    """A copy of what acting needs (task, policy, normalizer, horizon) at one
    iteration: evaluation episodes and recordings run from it beside training."""

    task: object
    policy: GaussianPolicy
    normalizer: ObsNormalizer
    horizon: int
    iteration: int


def snapshot(learner: Learner) -> PolicySnapshot:
    """The learner's policy and normalizer as they are now, copied."""
    return PolicySnapshot(learner.task, copy.deepcopy(learner.policy),
                          copy.deepcopy(learner.normalizer), learner.horizon,
                          learner.iteration)


def build(config: TrainConfig) -> Learner:
    """Construct task, policy, baseline, normalizer and generators from ``config``."""
    config.validate()
    task = registry.make(config.task, task_file=config.task_file or None,
                         options=config.task_options)
    # Four children: 0 seeds torch, 3 the baseline's minibatches; 1 and 2 are reserved
    # and not drawn from (the episodes have their own seeds, mjrl.seeding), so a
    # seed gives every stream the same numbers in every mjrl that spawns four.
    seeds = np.random.SeedSequence(config.seed).spawn(4)
    torch.manual_seed(int(seeds[0].generate_state(1)[0]))
    horizon = config.horizon or task.horizon
    discount = task.discount if config.discount is None else config.discount
    if (config.estimator == "total" and config.discount_from == "step"
            and discount ** (horizon - 1) < 1e-12):
        raise ConfigError(
            f"estimator total with discount_from step weights step h by gamma^-h, which "
            f"reaches {discount:g}^-{horizon - 1} here; use --discount-from start, "
            "a discount closer to 1 or a shorter horizon")

    fit_gen = torch.Generator().manual_seed(int(seeds[3].generate_state(1)[0]))
    policy = policy_of(config, task.obs_dim, task.act_dim, horizon)
    baseline = make_baseline(config.baseline, task.obs_dim, horizon, discount,
                             hidden=tuple(config.baseline_hidden), lr=config.baseline_lr,
                             epochs=config.baseline_epochs, reg=config.baseline_reg,
                             generator=fit_gen)
    normalizer = ObsNormalizer(task.obs_dim, enabled=config.normalize_obs)
    optimizer = make_optimizer(config.optimizer, policy.parameters(), config.lr,
                               npg_delta=config.npg_delta, npg_cg_iters=config.npg_cg_iters,
                               npg_damping=config.npg_damping,
                               npg_fisher_fraction=config.npg_fisher_fraction,
                               log_std_params=[p for n, p in policy.named_parameters()
                                               if n == "log_std_param"],
                               log_std_lr=config.log_std_lr)
    return Learner(config, task, policy, baseline, normalizer, optimizer, fit_gen,
                   sampling=sampling_mode(config.sampling, task, policy))


def sampling_mode(sampling: str, task, policy) -> str:
    """What ``sampling`` ("auto", "episodes" or "slots") means for ``task`` and
    ``policy``: "slots" needs a task mjrl simulates (`mjrl.sim.BatchSim`) and a
    policy without memory across steps; "auto" picks it for tasks that terminate."""
    why = None
    if getattr(task, "make_sim", None) is not None:
        why = f"task {task.name!r} brings its own simulator, which cannot restart one episode"
    elif not supports_slots(policy):
        why = f"the {type(policy).__name__} policy keeps a memory across steps"
    if sampling == "slots" and why is not None:
        raise ConfigError(f"sampling = 'slots' is not possible here: {why}; use sampling = "
                          "'episodes' (or 'auto')")
    if sampling == "slots" or (sampling == "auto" and why is None and task.terminates):
        return "slots"
    return "episodes"


def policy_of(config: TrainConfig, obs_dim: int, act_dim: int, horizon: int) -> GaussianPolicy:
    """The policy ``config`` describes, freshly initialized (torch's global generator)."""
    return make_policy(config.policy, obs_dim, act_dim, horizon,
                       hidden=tuple(config.hidden), activation=config.activation,
                       init_log_std=config.init_log_std, min_log_std=config.min_log_std,
                       max_log_std=config.max_log_std,
                       state_dependent_std=config.state_dependent_std,
                       rnn_size=config.rnn_size, noise_correlation=config.noise_correlation)


def _optimizer_state(baseline) -> dict:
    return baseline.optimizer.state_dict() if hasattr(baseline, "optimizer") else {}


def config_of(payload: dict, origin: str = "checkpoint") -> TrainConfig:
    """The `TrainConfig` saved in a checkpoint payload (an option it predates takes
    its `BEFORE_OPTIONS` value)."""
    try:
        values = tomllib.loads(payload["config"])["train"]
    except (KeyError, TypeError, tomllib.TOMLDecodeError):
        raise CheckpointError(
            f"{origin} holds no readable config; it is damaged or not an mjrl checkpoint: "
            "retrain, or resume from an intact copy"
        ) from None
    values = {**BEFORE_OPTIONS, **values}
    return TrainConfig().with_overrides(values, origin=origin).validate()


def load_learner(path: str | Path) -> Learner:
    """Rebuild a `Learner` from a checkpoint file or run directory."""
    payload = checkpoint.load(path)
    learner = build(config_of(payload, origin=str(checkpoint.path_of(path))))
    learner.load_state_dict(payload)
    return learner


def iteration_step(learner: Learner, sampler, env_steps: int = 0) -> dict:
    """One policy-gradient iteration (`describe_algorithm` names which); returns its metrics.

    ``sampler`` is a `mjrl.samplers` sampler (local or Ray); episode e (or slot s's
    k-th episode) of this iteration is seeded by (seed, iteration, e) (or (seed,
    iteration, s, k)), whichever backend samples it. ``env_steps``: the steps
    sampled before this iteration (for a step budget's schedule, ``max_env_steps``).
    """
    cfg = learner.config
    t0 = time.perf_counter()
    share = SlotSeeds if learner.sampling == "slots" else EpisodeSeeds
    seeds = share(cfg.seed, learner.iteration, 0, cfg.batch_episodes)
    traj = sampler.sample(learner.policy, learner.normalizer, seeds, learner.horizon)
    t_sample = time.perf_counter() - t0
    learner.join_fit()  # the baseline fitted on the last batch, beside this sampling
    # Finite-horizon objective: nothing is owed after step H (truncation), nor
    # after a termination; after an episode cut by its slot's budget the
    # baseline's value of the state there. Psi_h is the chosen form's weight of
    # the score at h.
    baseline = learner.baseline.predict(traj)
    cut = traj.cut if traj.cut is not None and bool(traj.cut.any()) else None
    owed = None if cut is None else learner.baseline.final_values(traj)
    weights = psi(traj.cost, traj.mask, learner.discount, cfg.estimator, cfg.discount_from,
                  baseline=baseline, gae_lambda=cfg.gae_lambda, bootstrap=owed,
                  terminated=traj.terminated, truncated=cut)
    if cfg.normalize_advantages and cfg.estimator == "advantage":
        weights = normalize(weights, traj.mask)
    # The scheduled step size of this update: lr (adam, sgd) or the KL delta (npg).
    # With a step budget the schedule runs over the steps (episodes that terminate
    # early make the iteration count unknown in advance).
    done, total = ((env_steps, cfg.max_env_steps) if cfg.max_env_steps
                   else (learner.iteration, cfg.iterations))
    step_size = (cfg.npg_delta if cfg.optimizer == "npg" else cfg.lr) * step_size_factor(
        cfg.lr_schedule, done, total)
    set_step_size(learner.optimizer, step_size)
    if traj.env_steps == 0:  # every episode diverged at its first step: nothing to learn
        stats = {"loss": float("nan"), "grad_norm": float("nan"), "skipped": True}
        skip_reason = "no_env_step"
    else:
        if cfg.optimizer == "npg":
            def step():
                return npg_update(learner.policy, learner.optimizer, traj, weights,
                                  fisher_rng(cfg.seed, learner.iteration))
        else:
            def step():
                return update(learner.policy, learner.optimizer, traj, weights,
                              cfg.max_grad_norm or None)
        stats = finite_update(step, learner.policy, learner.optimizer)
        skip_reason = "parameters" if stats.get("nonfinite_parameters") else "gradient"
    ctg = learner.baseline.targets(traj, owed, cut)
    ev = explained_variance(baseline, ctg, traj.mask)
    if not stats["skipped"]:  # a batch with a non-finite gradient teaches nothing
        # the normalizer first: the next sampling reads it while the fit may run
        learner.normalizer.update(traj.raw_obs[traj.mask.bool()].numpy())
        learner.fit_baseline(traj, ctg)
    learner.iteration += 1
    # episode statistics over the episodes that ended (a cut one is a fragment)
    ended = traj.finished if bool(traj.finished.any()) else torch.ones(traj.n, dtype=torch.bool)
    ep_cost = traj.episode_cost[ended]
    lengths = traj.mask.sum(0)[ended]
    returns = learner.task.benchmark_return(ep_cost.double().numpy(), lengths.numpy())
    return {
        "iteration": learner.iteration,
        "cost_mean": float(ep_cost.mean()),
        "cost_min": float(ep_cost.min()),
        "cost_max": float(ep_cost.max()),
        # the key keeps its name: metrics.jsonl files and readers use it
        **({} if returns is None else {"score_mean": float(np.mean(returns))}),
        "episode_length": float(lengths.mean()),
        "env_steps_iter": traj.env_steps,
        **({} if traj.cut is None else {"episodes": traj.n,
                                        "cut_episodes": int(traj.cut.sum())}),
        "diverged": int(traj.diverged.sum()),
        "terminated": int(traj.terminated.sum()),
        "loss": stats["loss"],
        "grad_norm": stats["grad_norm"],
        "step_size": step_size,
        **({"kl": stats["kl"]} if "kl" in stats else {}),
        "skipped_update": stats["skipped"],
        # why: "gradient" (a non-finite loss or gradient), "parameters" (the update
        # made them non-finite) or "no_env_step" (no finite step in the batch)
        **({"skip_reason": skip_reason} if stats["skipped"] else {}),
        "log_std_mean": learner.policy.mean_log_std(traj.obs),
        "explained_variance": ev,
        "sample_seconds": t_sample,
        "iteration_seconds": time.perf_counter() - t0,
        **getattr(sampler, "last", {}),  # Ray: workers, restarts, transfer bytes, timings
    }


@torch.no_grad()
def evaluate(learner: Learner | PolicySnapshot, episodes: int, seed: int = 12345,
             deterministic: bool = True, threads: int | None = None):
    """Run the (deterministic) policy for ``episodes``; returns the trajectories.

    Its episodes draw from their own generators and simulator, so evaluating
    (from a `snapshot`, on another thread too) changes nothing in the run."""
    sim = make_sim(learner.task, episodes, nthread=threads)
    try:
        return sample(learner.policy, sim, learner.normalizer, np.random.default_rng(seed),
                      torch.Generator().manual_seed(seed), deterministic=deterministic,
                      horizon=learner.horizon)
    finally:
        sim.close()
