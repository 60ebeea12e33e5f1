"""Learning quality: train tasks for a budget over seeds; a results table and curves.

For every task and seed, trains with the task's tuned defaults (``tasks/<task>.toml``,
as ``mjrl train <task>`` does) for an env-step budget (``max_env_steps``: a run stops
at the iteration that reaches it, so tasks whose episodes terminate early get their
full budget too). Before training and each time another 1/``--curve-points`` of the
budget is used, the deterministic policy (mean action) is evaluated on ``--eval-episodes``
fixed initial states (seed 12345, as ``mjrl eval``); the last evaluation is the
final score. Evaluation draws from its own generators, so it does not change the run.

Writes into ``--out`` (default docs/results/):

* ``learning.md``: per task the env steps, wall-clock, and over seeds the interquartile
  mean (IQM) of the final result with its 95% stratified-bootstrap interval, the worst
  seed and the share of seeds at or above the task's target (`TARGETS`): for the mirrors
  the benchmark's score (dm_control: ``length - cost``, gymnasium: ``-cost``) next to
  the published anchor, for the cost-only tasks the deterministic episode cost and
  final / initial; plus the exact command that reproduces the table (statistics:
  `mjrl.statistics`);
* ``learning-<task>.png``: the score (mirrors) or episode cost vs env steps: each seed,
  the median over seeds and the interquartile band;
* ``learning-aggregate.png``: every task on one figure (IQM and interval of score /
  target and of final / initial cost, every seed as a dot) and the mirrors'
  performance profile;
* ``learning.json``: every curve point, for re-plotting;
* with ``--screenshots``, ``screenshot-<task>.png``: the 3D view of seed 0's final
  policy at ``--screenshot-step`` (needs a Vulkan adapter, see ``mjrl replay``).
  Seed 0's run always records one episode of its final policy in
  ``<runs-dir>/<task>-seed<seed>/episodes.rrd``, for ``mjrl replay``.

Every finished run is saved in ``learning.json`` at once. An interrupted invocation
is continued by running the same command with ``--resume``: the runs it would train
identically (same task, seed, budget, config and ``--curve-points``, and the same CPU
and MuJoCo, torch and numpy versions, see `software`) are taken from
``learning.json``, the others are trained. The runs are seeded, so the table is the
one an uninterrupted invocation would write; it says how many runs were carried over.
The same holds after changing the command, say one task's budget or tuned defaults:
only the runs that change are trained again.

    python bench/learning.py --tasks pendulum-swingup --env-steps 200000 --seeds 0,1,2
    mjrl bench learning --tasks reacher,point-mass-reach --env-steps 100000,50000
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np

# Published results the issues measure against (score = the benchmark's episode return),
# each with its source:
# - SB3-zoo: rl-baselines3-zoo's benchmark table (gymnasium v3 envs, one run each);
# - CleanRL PPO 1M: ppo_continuous_action.py at its default 1M env steps, mean over 3
#   seeds (docs.cleanrl.dev/rl-algorithms/ppo/, tag v1.0.0-13-gcbd83f6; gymnasium v4 and
#   dm_control via shimmy); CleanRL PPO 8M: the same script for 8M steps, 10 seeds
#   (docs.cleanrl.dev/rl-algorithms/rpo/, the PPO column);
# - SAC 1M (tdmpc2): the mean over the 3 seeds at step 1,000,000 of
#   github.com/nicklashansen/tdmpc2 results/sac/<task>.csv.
# The scores are the papers' (their training policies' returns); ours are deterministic
# evaluations.
ANCHORS = {
    "half-cheetah": "Spinning Up VPG 3M: ~630; SB3-zoo A2C 1M: 3041, PPO 1M: 5819 "
                    "(target >= 1500 at 3M)",
    "hopper": "Spinning Up VPG 3M: ~815; SB3-zoo A2C 1M: 733, PPO 1M: 2410 "
              "(target >= 1500 at 3M)",
    "walker2d": "Spinning Up VPG 3M: ~470; SB3-zoo A2C 1M: 582, PPO 1M: 3479 "
                "(target >= 1000 at 3M)",
    "swimmer": "Spinning Up VPG 3M: ~52; SB3-zoo A2C 1M: 201, PPO 1M: 282 "
               "(target >= 100 at 3M)",
    "ant": "SB3-zoo PPO 1M: 1327; ARS 75M: 2334; CleanRL PPO 8M: 1824 (target >= 2500 at 5M)",
    "humanoid": "SB3-zoo SAC 2M: 6232; CleanRL PPO 1M: 716, 8M: 583 (target >= 2000 at 10M)",
    "humanoid-standup": "CleanRL PPO 8M: 109326 (target >= 100000 at 3M)",
    "inverted-pendulum": "CleanRL PPO 1M: 963, 8M: 889 (target 1000 within 200k)",
    "inverted-double-pendulum": "CleanRL PPO 8M: 5626 (target >= 9000 at 1M)",
    "gym-reacher": "CleanRL PPO 8M: -4.65 (target >= -5 at 1M)",
    "pusher": "CleanRL PPO 1M: -40.4, 8M: -30.4 (target >= -25 at 1M)",
    "dmc-cartpole-swingup": "CleanRL PPO 1M: 641, 8M: 584; SAC 1M: 839 (target >= 700 "
                            "at 3M)",
    "dmc-pendulum-swingup": "CleanRL PPO 1M: 243, 8M: 465; SAC 1M: 354",
    "dmc-cheetah-run": "CleanRL PPO 1M: 433, 8M: 474; SAC 1M: 730",
    "dmc-walker-stand": "CleanRL PPO 1M: 564, 8M: 454; SAC 1M: 949",
    "dmc-walker-walk": "CleanRL PPO 1M: 393, 8M: 309; SAC 1M: 957",
    "dmc-walker-run": "CleanRL PPO 1M: 126, 8M: 124; SAC 1M: 635",
    "dmc-hopper-stand": "CleanRL PPO 1M: 2.7, 8M: 3.1; SAC 1M: 302",
    "dmc-finger-spin": "CleanRL PPO 1M: 590, 8M: 628; SAC 1M: 878",
    "dmc-reacher-easy": "CleanRL PPO 1M: 626, 8M: 769; SAC 1M: 914",
    "dmc-reacher-hard": "CleanRL PPO 1M: 444, 8M: 637; SAC 1M: 928",
    "dmc-ball_in_cup-catch": "CleanRL PPO 1M: 901, 8M: 938; SAC 1M: 978",
    "dmc-point_mass-easy": "CleanRL PPO 1M: 274, 8M: 530; SAC 1M: none published",
    "dmc-cartpole-balance": "CleanRL PPO 1M: 855, 8M: 792; SAC 1M: 998",
    "dmc-cartpole-swingup_sparse": "CleanRL PPO 1M: 51, 8M: 240; SAC 1M: 790",
    "dmc-humanoid-stand": "CleanRL PPO 1M: 6.6, 8M: 21; SAC 1M: 6.4",
}

# Scores every seed should reach (the learning-quality issues' targets), at the budgets
# of the committed tables. A task without one reports no share. The dm_control suite's
# target (issue 26) is published PPO at the same or a larger budget: CleanRL's at 8M,
# or at 1M where that is higher, against our 3M.
TARGETS = {"half-cheetah": 1500.0, "hopper": 1500.0, "walker2d": 1000.0, "swimmer": 100.0,
           "dmc-cartpole-swingup": 700.0,
           "ant": 2500.0, "humanoid": 2000.0, "humanoid-standup": 100000.0,
           "inverted-pendulum": 1000.0, "inverted-double-pendulum": 9000.0,
           "gym-reacher": -5.0, "pusher": -25.0,
           "dmc-cheetah-run": 474.0, "dmc-walker-stand": 564.0, "dmc-walker-walk": 393.0,
           "dmc-walker-run": 126.0, "dmc-hopper-stand": 3.1, "dmc-finger-spin": 628.0,
           "dmc-reacher-easy": 769.0, "dmc-reacher-hard": 637.0,
           "dmc-ball_in_cup-catch": 938.0, "dmc-point_mass-easy": 530.0,
           "dmc-cartpole-balance": 855.0, "dmc-cartpole-swingup_sparse": 240.0,
           "dmc-humanoid-stand": 21.0}


def _ints(text: str, what: str) -> list[int]:
    """Comma-separated integers; ``a-b`` is the range a..b (seeds ``0-4``)."""
    values = []
    try:
        for v in text.replace(",", " ").split():
            lo, dash, hi = v.partition("-")
            if dash and lo:
                values += range(int(lo), int(hi) + 1)
            else:
                values.append(int(float(v)))
    except ValueError:
        raise SystemExit(f"learning: {what} {text!r} is invalid: give integers like 1,2 "
                         "(or a range like 0-4)") from None
    if not values or min(values) < 0:
        raise SystemExit(f"learning: {what} {text!r} is invalid: give integers >= 0")
    return values


def _same_run(saved: dict, want: dict) -> bool:
    """Whether a saved run's config is ``want``. A key the saved run lacks is an
    option added to TrainConfig since; it matches when ``want`` has it at its
    default, which is the behaviour from before the option existed. A value that
    once meant "the task's" (horizon 0, discount -1) is the unset None it means now."""
    from dataclasses import fields

    from mjrl.config import LEGACY_UNSET, TrainConfig

    defaults = json.loads(json.dumps(TrainConfig().__dict__))
    added = {f.name: defaults[f.name] for f in fields(TrainConfig) if f.name not in saved}
    saved = {k: None if k in LEGACY_UNSET and v == LEGACY_UNSET[k] else v
             for k, v in saved.items()}
    return {**added, **saved} == want


def defaults_file(task: str, defaults: str | None) -> str:
    """Where a task's defaults come from, as the table names it."""
    if defaults is None:
        return f"tasks/{task}.toml"
    return "the built-in TrainConfig defaults" if defaults == "none" else f"{defaults}/{task}.toml"


def task_config(task: str, defaults: str | None, **overrides):
    """``task``'s TrainConfig before ``--set``: its tuned defaults (``tasks/<task>.toml``,
    ``defaults`` None), the built-in defaults alone (``"none"``), or the keys of
    ``<defaults>/<task>.toml``, which must exist."""
    from mjrl.config import ConfigError, TrainConfig, for_task, read_toml

    if defaults is None:
        return for_task(task, **overrides)
    cfg = TrainConfig(task=task)
    if defaults != "none":
        path = Path(defaults) / f"{task}.toml"
        if not path.is_file():
            raise ConfigError(f"--defaults {defaults}: there is no {path} for task {task}; "
                              "write one, or leave the task out")
        data = read_toml(path)
        if "task" in data:
            raise ConfigError(f"{path}: a task's defaults must not set 'task'; remove it")
        cfg = cfg.with_overrides(data, origin=str(path))
    return cfg.with_overrides(overrides, origin="overrides")


def run_config(task: str, env_steps: int, seed: int, args, record: bool):
    """The TrainConfig of one run: the task's defaults (`task_config`), ``--set``, the
    budget. With ``--plain-reinforce``, a run that is not REINFORCE itself (GAE lambda
    < 1, or the natural gradient) is refused."""
    from mjrl.config import (
        ConfigError,
        describe_algorithm,
        fit_task_defaults,
        is_plain_reinforce,
        npg_ignores_lr,
    )

    overrides = dict(kv.split("=", 1) for kv in args.set)
    cfg = task_config(task, args.defaults, seed=seed, eval_episodes=args.eval_episodes,
                      record_episodes=1 if record else 0, threads=args.threads)
    cfg = fit_task_defaults(cfg.with_overrides(overrides, origin="--set"), overrides)
    source = npg_ignores_lr(cfg, overrides, [(overrides, "--set")])
    if source:
        source = source if source == "--set" else defaults_file(task, args.defaults)
        raise ConfigError(f"--set lr has no effect on {task}, whose optimizer is npg (from "
                          f"{source}); set npg_delta, or optimizer=adam to use lr")
    if args.plain_reinforce and not is_plain_reinforce(cfg.validate()):
        raise ConfigError(f"--plain-reinforce: {task} would train with "
                          f"{describe_algorithm(cfg)} (from "
                          f"{defaults_file(task, args.defaults)} and --set); REINFORCE needs "
                          "gae_lambda = 1 and optimizer adam or sgd")
    # The budget is in env steps (max_env_steps); episodes that terminate early
    # take fewer steps per iteration, so the iteration count is only a bound
    # (every episode takes at least one step).
    iterations = max(1, math.ceil(env_steps / cfg.validate().batch_episodes))
    return cfg.with_overrides({"iterations": iterations, "max_env_steps": env_steps}).validate()


def software() -> dict:
    """What a run's numbers depend on besides its config: the CPU and the versions of
    the libraries that do its arithmetic. A seeded run trains bit for bit the same
    only with all of them the same; chaotic tasks (swimmer, half-cheetah) end
    elsewhere under another MuJoCo version (docs/results/tuning.md, "Reproducing")."""
    import mujoco
    import torch

    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")),
                       cpu)
    except OSError:
        pass
    return {"cpu": cpu, "mujoco": mujoco.__version__, "torch": torch.__version__,
            "numpy": np.__version__}


def _software_text(sw: dict | None) -> str:
    if not sw:
        return "no versions recorded"
    return f"mujoco {sw['mujoco']}, torch {sw['torch']}, numpy {sw['numpy']} on {sw['cpu']}"


def run_one(task: str, env_steps: int, seed: int, args, run_dir: Path, record: bool) -> dict:
    """Train one seed; returns its curve ``[(env_steps, cost_mean, cost_std, score)]``."""
    from mjrl.learner import build, evaluate
    from mjrl.train import Callback, train

    cfg = run_config(task, env_steps, seed, args, record)
    marks = [env_steps * k / max(1, args.curve_points) for k in range(1, args.curve_points + 1)]
    curve, eval_seconds = [], [0.0]

    def point(learner, steps):
        t = time.perf_counter()
        traj = evaluate(learner, args.eval_episodes, threads=args.threads or None)
        eval_seconds[0] += time.perf_counter() - t
        cost = traj.episode_cost.double().numpy()
        score = learner.task.benchmark_return(cost, traj.mask.sum(0).numpy())
        curve.append({"env_steps": int(steps), "iteration": learner.iteration,
                      "cost_mean": float(cost.mean()), "cost_std": float(cost.std()),
                      "score_mean": None if score is None else float(np.mean(score))})

    class Curve(Callback):
        def on_iteration(self, trainer, metrics):
            if marks and trainer.env_steps >= marks[0]:  # the last mark is the budget
                while marks and trainer.env_steps >= marks[0]:
                    marks.pop(0)
                point(trainer.learner, trainer.env_steps)

    point(build(cfg), 0)  # the same initial policy the run starts from (same seed)
    eval_seconds[0] = 0.0
    t0 = time.perf_counter()
    result = train(cfg, run_dir, overwrite=True, progress=False, callbacks=[Curve()])
    wall = time.perf_counter() - t0
    if curve[-1]["iteration"] != result.learner.iteration:  # stopped by --iterations
        point(result.learner, result.metrics[-1]["env_steps"])
    # training alone: the curve's evaluations ran inside the training loop's clock
    train_wall = result.metrics[-1]["wall_seconds"] - eval_seconds[0]
    return {"task": task, "seed": seed, "config": cfg.__dict__, "curve": curve,
            "env_steps": result.metrics[-1]["env_steps"], "train_seconds": train_wall,
            "wall_seconds": wall, "benchmark": result.learner.task.benchmark,
            "run_dir": str(run_dir), "software": software()}


def _num(x: float, digits: int = 3) -> str:
    """Whole numbers from 100 up (scores like 4775), else ``digits`` significant."""
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.{digits}g}"


def _pm(values) -> str:
    a = np.asarray(values, dtype=float)
    return f"{_num(a.mean())} +- {_num(a.std(), 2)}"


def _iqm_ci(values) -> str:
    """``IQM [low, high]``: the interquartile mean over seeds and its 95% interval."""
    from mjrl.statistics import iqm_interval

    mid, low, high = iqm_interval(values)
    return f"{_num(mid)} [{_num(low)}, {_num(high)}]"


def final_scores(rs: list[dict]) -> list[float]:
    """Each seed's final benchmark score (mirrors), or None for a cost-only task."""
    return [r["curve"][-1]["score_mean"] for r in rs]


def table(runs: dict[str, list[dict]], command: str, defaults: str | None = None) -> str:
    """The results: one table for the benchmark mirrors (scores, higher is better) and
    one for the cost-only tasks (the deterministic policy's episode cost, lower is
    better), each with the IQM over seeds, its 95% stratified-bootstrap interval, the
    worst seed and, for a task with a target, the share of seeds that reach it."""
    from mjrl.statistics import iqm

    mirrors = {t: rs for t, rs in runs.items() if None not in final_scores(rs)}
    costs = {t: rs for t, rs in runs.items() if t not in mirrors}
    seeds = sorted({r["seed"] for rs in runs.values() for r in rs})
    source = ("its tuned defaults (`tasks/<task>.toml`)" if defaults is None
              else "the built-in `TrainConfig` defaults" if defaults == "none"
              else f"its defaults in `{defaults}/<task>.toml`")
    lines = [
        "# Learning results", "",
        f"Reproduce with (from the repository root): `{command}`", "",
        f"Each task trains with {source} for its env-step "
        f"budget, once per seed ({len(seeds)} seeds: {', '.join(map(str, seeds))}). A run's "
        "result is its deterministic policy's (mean action) mean over the evaluation "
        "episodes (fixed initial states). Over seeds: IQM = interquartile mean (the mean of "
        "the middle 50% of the seeds; with 3 or fewer, the plain mean), [95% stratified-"
        "bootstrap confidence interval], the worst seed, and the share of seeds at or above "
        "the target. Wall-clock = training seconds per seed (mean), evaluations excluded.",
        "",
    ]
    if mirrors:
        lines += [
            "## Benchmark mirrors (score = the benchmark's episode return)", "",
            "| task | env steps | wall-clock (s) | score IQM [95% CI] | worst seed "
            "| seeds >= target | each seed | published anchor |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for task, rs in mirrors.items():
            scores = final_scores(rs)
            target = TARGETS.get(task)
            share = (f"{sum(v >= target for v in scores)}/{len(scores)} (>= {_num(target)})"
                     if target is not None else "-")
            lines.append(
                f"| {task} | {_steps(rs)} | {_wall(rs)} | {_iqm_ci(scores)} "
                f"| {_num(min(scores))} | {share} | {', '.join(_num(v) for v in scores)} "
                f"| {ANCHORS.get(task, '-')} |")
        lines.append("")
    if costs:
        lines += [
            "## Cost-only tasks (the deterministic policy's episode cost)", "",
            "| task | env steps | wall-clock (s) | initial cost | final cost IQM [95% CI] "
            "| final / initial IQM (worst seed) | each seed's final cost |",
            "|---|---|---|---|---|---|---|",
        ]
        for task, rs in costs.items():
            init = [r["curve"][0]["cost_mean"] for r in rs]
            final = [r["curve"][-1]["cost_mean"] for r in rs]
            frac = [f / i if i > 0 else math.nan for f, i in zip(final, init, strict=True)]
            lines.append(
                f"| {task} | {_steps(rs)} | {_wall(rs)} | {_pm(init)} | {_iqm_ci(final)} "
                f"| {iqm(frac):.3f} ({np.nanmax(frac):.3f}) "
                f"| {', '.join(_num(v) for v in final)} |")
        lines.append("")
    lines += ["## The algorithm of each task", "",
              "What each task's runs train with (`mjrl.config.describe_algorithm`; Psi is "
              "the weight of the action score, docs/estimators.md):", "",
              "| task | algorithm |", "|---|---|"]
    lines += [f"| {task} | {algorithm(rs)} |" for task, rs in runs.items()]
    lines.append("")
    made = sorted({_software_text(r.get("software")) for rs in runs.values() for r in rs})
    where = ("`tasks/<task>.toml`" if defaults is None else "the built-in `TrainConfig`"
             if defaults == "none" else f"`{defaults}/<task>.toml`")
    lines += ["Curves: `learning-<task>.png` (median over seeds, the interquartile band, and "
              "each seed); over tasks: `learning-aggregate.png`; raw points: "
              f"`learning.json`. The defaults are in {where}.",
              f"Made with {'; '.join(made)} (a seed reproduces bit for bit only with the "
              "same).", ""]
    return "\n".join(lines)


def algorithm(rs: list[dict]) -> str:
    """`describe_algorithm` of a task's runs (its seeds differ only in the seed), with
    the task's discount when the config leaves it unset."""
    from mjrl import registry
    from mjrl.config import TrainConfig, describe_algorithm

    if "config" not in rs[0]:
        return "not recorded"
    cfg = TrainConfig().with_overrides({k: v for k, v in rs[0]["config"].items()
                                        if k in TrainConfig.__dataclass_fields__})
    task = None
    if cfg.discount is None:
        task = registry.make(cfg.task, task_file=cfg.task_file or None,
                             options=cfg.task_options)
    return describe_algorithm(cfg, task)


def _steps(rs: list[dict]) -> str:
    return f"{int(np.mean([r['env_steps'] for r in rs])):,}"


def _wall(rs: list[dict]) -> str:
    return f"{np.mean([r['train_seconds'] for r in rs]):.0f}"


def plot(task: str, rs: list[dict], path: Path) -> None:
    """The learning curve of one task, in `mjrl.viz.plots`' style (as `mjrl plot`): each
    seed faint, the median over seeds, and the interquartile band (25th to 75th
    percentile over seeds) shaded."""
    from mjrl.viz import plots

    plt = plots.pyplot()
    key = "score_mean" if rs[0]["curve"][-1]["score_mean"] is not None else "cost_mean"
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    curves = [(np.array([p["env_steps"] for p in r["curve"]], dtype=float),
               np.array([p[key] for p in r["curve"]], dtype=float)) for r in rs]
    plots.draw_seeds(ax, curves, "tab:blue", "deterministic policy", median_color="black")
    if key == "score_mean" and task in TARGETS:
        ax.axhline(TARGETS[task], color="tab:red", lw=1, ls="--", label="target")
    ylabel = (("benchmark score (" + rs[0]["benchmark"] + ")") if key == "score_mean"
              else "episode cost (deterministic policy)")
    plots.finish(fig, ax, path, "env steps", ylabel, task)


def target_ratio(scores, target: float) -> np.ndarray:
    """Scores on the scale of their target, 1 + (score - target) / |target|: score /
    target for a positive target; for a negative one (a return that only costs, as the
    reacher's and pusher's) 1 at the target, more above it, 2 at a return of 0."""
    return 1.0 + (np.asarray(scores, dtype=float) - target) / abs(target)


def normalized_results(runs: dict[str, list[dict]]) -> tuple[dict, dict]:
    """Each task's final results on a scale shared across tasks, for the aggregate
    figure: ``({mirror: score / target}, {cost-only task: final / initial cost})``.
    Mirrors without a target are left out."""
    mirrors, costs = {}, {}
    for task, rs in runs.items():
        scores = final_scores(rs)
        if None not in scores:
            if task in TARGETS:
                mirrors[task] = target_ratio(scores, TARGETS[task])
            continue
        init = np.array([r["curve"][0]["cost_mean"] for r in rs])
        final = np.array([r["curve"][-1]["cost_mean"] for r in rs])
        costs[task] = np.where(init > 0, final / np.where(init > 0, init, 1), np.nan)
    return mirrors, costs


def _intervals(ax, results: dict, color: str, xlabel: str, title: str) -> None:
    """One row per task: its 95% interval as a bar, its IQM as a tick, each seed a dot."""
    from mjrl.statistics import iqm_interval

    for i, values in enumerate(results.values()):
        mid, low, high = iqm_interval(values)
        ax.plot([low, high], [i, i], lw=7, alpha=0.35, color=color, solid_capstyle="butt")
        ax.plot([mid], [i], "|", ms=16, mew=2.5, color="black")
        ax.plot(values, np.full(len(values), i), ".", ms=6, color=color)
    ax.set_yticks(range(len(results)), list(results))
    ax.set_ylim(len(results) - 0.5, -0.5)
    ax.set_xlabel(xlabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="x")


def plot_aggregate(runs: dict[str, list[dict]], path: Path) -> bool:
    """One figure over tasks, in the style of rliable: per task the IQM over seeds with
    its 95% stratified-bootstrap interval and every seed as a dot (the mirrors' score /
    target; the cost-only tasks' final / initial cost), and the performance profile of
    the mirrors (the fraction of all their runs whose score / target exceeds tau, with
    its bootstrap band). Returns False when there is nothing to draw."""
    from mjrl.statistics import performance_profile, profile_band

    mirrors, costs = normalized_results(runs)
    panels = [p for p in ("mirrors", "costs", "profile")
              if (mirrors if p != "costs" else costs)]
    if not panels:
        return False
    from mjrl.viz.plots import pyplot

    plt = pyplot()
    rows = max(len(mirrors), len(costs))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 0.45 * rows + 2),
                             dpi=100, squeeze=False)
    axes = dict(zip(panels, axes[0], strict=True))
    seeds = max(len(v) for v in [*mirrors.values(), *costs.values()])
    if mirrors:
        ax = axes["mirrors"]
        _intervals(ax, mirrors, "tab:blue", "score / target (higher is better)",
                   f"mirrors: IQM over seeds [95% CI] (n <= {seeds})")
        ax.axvline(1.0, color="tab:red", lw=1, ls="--")
        x = axes["profile"]
        width = max(len(v) for v in mirrors.values())
        matrix = np.full((width, len(mirrors)), np.nan)
        for j, values in enumerate(mirrors.values()):
            matrix[:len(values), j] = values
        taus = np.linspace(0, max(2.0, float(np.nanmax(matrix)) * 1.05), 200)
        low, high = profile_band(matrix, taus)
        x.fill_between(taus, low, high, alpha=0.25, color="tab:blue", lw=0,
                       label="95% bootstrap band")
        x.plot(taus, performance_profile(matrix, taus), color="tab:blue", lw=2)
        x.axvline(1.0, color="tab:red", lw=1, ls="--", label="target")
        x.set_xlabel("tau (score / target)")
        x.set_ylabel("fraction of runs with score / target > tau")
        x.set_title(f"performance profile of the mirrors ({int(np.isfinite(matrix).sum())} "
                    "runs)")
        x.set_ylim(0, 1.02)
        x.grid(alpha=0.3)
        x.legend()
    if costs:
        _intervals(axes["costs"], costs, "tab:green", "final / initial episode cost "
                   "(lower is better)", "cost-only tasks: IQM over seeds [95% CI]")
        axes["costs"].set_xlim(left=0)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mjrl bench learning", description=__doc__.split("\n")[0])
    p.add_argument("--tasks", default="pendulum-swingup,cartpole-balance,cartpole-swingup,"
                   "acrobot-swingup,point-mass-reach,reacher", help="comma-separated tasks "
                   "(default: the six smooth-cost built-in tasks)")
    p.add_argument("--env-steps", default="200000",
                   help="env-step budget per run: one value, or one per task (comma-separated)")
    p.add_argument("--seeds", default="0-4",
                   help="comma-separated seeds, or a range like 0-9 (default: 0-4)")
    p.add_argument("--out", default="docs/results", help="output folder (default: docs/results)")
    p.add_argument("--runs-dir", default="runs/bench-learning",
                   help="where the run directories go (default: runs/bench-learning)")
    p.add_argument("--eval-episodes", type=int, default=10,
                   help="deterministic evaluation episodes per curve point (default: 10)")
    p.add_argument("--curve-points", type=int, default=10,
                   help="evaluations per run after the initial one (default: 10)")
    p.add_argument("--threads", type=int, default=0, help="simulator threads; 0 = all cores")
    p.add_argument("--defaults", metavar="DIR", default=None,
                   help="read each task's defaults from DIR/<task>.toml (which must exist) "
                   "instead of its tuned defaults tasks/<task>.toml; 'none' = the built-in "
                   "TrainConfig defaults only (e.g. --defaults bench/reinforce)")
    p.add_argument("--plain-reinforce", action="store_true",
                   help="refuse, before anything runs, a task whose runs would not be "
                   "REINFORCE itself: gae_lambda must be 1 and the optimizer adam or sgd")
    p.add_argument("--jobs", type=int, default=1,
                   help="runs trained at once, each in its own process (default: 1); on 2 "
                   "cores 2 keeps both busy while a run updates on one thread; every run's "
                   "numbers are those it gives alone")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config option for every run, repeatable (e.g. lr=0.01)")
    p.add_argument("--resume", action="store_true",
                   help="reuse the finished runs saved in --out's learning.json that this "
                        "command would train identically (same task, seed, budget, config, "
                        "--curve-points, CPU and library versions), and train the rest: "
                        "continues an interrupted invocation, or one whose command or task "
                        "defaults changed since")
    p.add_argument("--screenshots", action="store_true",
                   help="render screenshot-<task>.png of seed 0's final policy (needs Vulkan)")
    p.add_argument("--screenshot-step", type=int, default=None,
                   help="control step shown in the screenshots (default: the last)")
    return p


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    budgets = _ints(args.env_steps, "--env-steps")
    if len(budgets) not in (1, len(tasks)):
        raise SystemExit(f"learning: --env-steps has {len(budgets)} values for {len(tasks)} "
                         "tasks; give one value or one per task")
    budgets = budgets * len(tasks) if len(budgets) == 1 else budgets
    seeds = _ints(args.seeds, "--seeds")
    if args.jobs < 1:
        raise SystemExit(f"learning: --jobs {args.jobs} is invalid: give 1 or more")
    for kv in args.set:
        if "=" not in kv:
            raise SystemExit(f"learning: --set {kv!r} is invalid: give KEY=VALUE")
    from mjrl import registry

    for task, budget in zip(tasks, budgets, strict=True):
        registry.make(task)  # an unknown task or a bad --set fails here, before anything runs
        run_config(task, budget, seeds[0], args, record=True)
    out, runs_dir = Path(args.out), Path(args.runs_dir)
    out.mkdir(parents=True, exist_ok=True)
    # `mjrl bench learning ARGS` runs the same script with the same ARGS
    command = " ".join(["python bench/learning.py",
                        *map(shlex.quote, [a for a in argv if a != "--resume"])])
    saved_path = out / "learning.json"
    carried = {}
    if args.resume and saved_path.exists():
        try:
            saved = json.loads(saved_path.read_text())
            # any saved run this command would train identically: the same config
            # (task, seed, budget, every option) and the same evaluation marks
            carried = {(r["task"], r["seed"]): r for rs in saved["runs"].values() for r in rs
                       if len(r["curve"]) == args.curve_points + 1}
        except (ValueError, KeyError, TypeError) as exc:
            raise SystemExit(f"learning: --resume: {saved_path} is unreadable ({exc}); "
                             "move it away to start afresh") from None
    here = software()
    t0 = time.perf_counter()
    todo, results, how = [], {}, {}
    for task, budget in zip(tasks, budgets, strict=True):
        for seed in seeds:
            record = seed == seeds[0]
            old = carried.get((task, seed))
            # a finished run is reused only if this command would train exactly that run
            want = json.loads(json.dumps(run_config(task, budget, seed, args, record).__dict__))
            same = old is not None and _same_run(old["config"], want)
            if same and old.get("software") == here:
                results[task, seed] = old
                how[task, seed] = f"carried over from {saved_path}"
                continue
            if same:
                print(f"{task} seed {seed}: retrained, saved with "
                      f"{_software_text(old.get('software'))}, this machine has "
                      f"{_software_text(here)}", flush=True)
            todo.append((task, budget, seed, record))
    reused = len(results)
    reported: list[str] = []  # the tasks whose plots and table rows are written

    def finished(task: str, seed: int, r: dict | None = None) -> None:
        """Print a run's line and save it at once (an interrupted invocation resumes
        from learning.json); write a task's curves, screenshot and table row once its
        last seed is in, in task order."""
        if r is not None:
            results[task, seed] = r
            how[task, seed] = f"{r['train_seconds']:.0f} s"
        c = results[task, seed]["curve"]
        print(f"{task} seed {seed}: {results[task, seed]['env_steps']:,} env steps, "
              f"{how[task, seed]}, cost {c[0]['cost_mean']:.3f} -> {c[-1]['cost_mean']:.3f}",
              flush=True)
        saved = {t: [results[t, s] for s in seeds if (t, s) in results] for t in tasks}
        _write(saved_path, json.dumps({"command": command,
                                       "runs": {t: rs for t, rs in saved.items() if rs}},
                                      indent=1))
        for t in tasks[len(reported):]:
            if len(saved[t]) < len(seeds):
                break
            reported.append(t)
            runs = {t: saved[t] for t in reported}
            plot(t, runs[t], out / f"learning-{t}.png")
            plot_aggregate(runs, out / "learning-aggregate.png")
            if args.screenshots:
                _screenshot(runs[t][0], out / f"screenshot-{t}.png", args.screenshot_step)
            write_table(runs)

    def write_table(runs: dict) -> None:
        text = table(runs, command, args.defaults)
        if reused:
            text += (f"{reused} of {len(tasks) * len(seeds)} runs were carried over from an "
                     "earlier invocation (`--resume`: each is a run this command trains "
                     "identically); every run's wall-clock is its own.\n")
        elapsed = time.perf_counter() - t0
        done = len(runs) == len(tasks)  # the table is rewritten after each task
        text += ((f"Total wall-clock of the invocation: {elapsed:.0f} s.\n" if not reused else
                  f"Wall-clock of the resumed invocation: {elapsed:.0f} s.\n") if done
                 else f"Incomplete: {len(runs)} of {len(tasks)} tasks done so far.\n")
        _write(out / "learning.md", text)
        if done:
            print(text)

    for task, seed in list(results):  # the carried-over runs, in task and seed order
        finished(task, seed)
    if args.jobs <= 1:
        for task, budget, seed, record in todo:
            finished(task, seed, run_one(task, budget, seed, args,
                                         runs_dir / f"{task}-seed{seed}", record=record))
    else:
        _run_in_parallel(todo, args, runs_dir, finished)
    return {t: [results[t, s] for s in seeds] for t in tasks}


def _run_in_parallel(todo: list, args, runs_dir: Path, finished) -> None:
    """Train the runs ``todo`` in ``args.jobs`` processes, each run as `run_one` trains
    it alone (the same config, so the same numbers), reporting each as it ends. Each
    process's simulator uses ``--threads`` threads: with 2 jobs on 2 cores one job's
    update overlaps the other's sampling. SIGTERM, like Ctrl-C, reaches every process,
    whose run checkpoints (train()'s contract), and then ends the invocation."""
    import multiprocessing
    import signal
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # the processes import this file as the module `learning`: run as a script or by
    # `mjrl bench learning` (runpy) it is `__main__`, which they cannot import by name
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import learning

    pool = ProcessPoolExecutor(max_workers=args.jobs,
                               mp_context=multiprocessing.get_context("spawn"))

    def forward(signum, frame):
        for proc in list(getattr(pool, "_processes", {}).values()):
            if proc.is_alive():
                os.kill(proc.pid, signum)
        exc = KeyboardInterrupt()
        exc.signum = signum
        raise exc

    previous = signal.signal(signal.SIGTERM, forward)
    try:
        futures = {pool.submit(learning.run_one, task, budget, seed, args,
                               runs_dir / f"{task}-seed{seed}", record): (task, seed)
                   for task, budget, seed, record in todo}
        for future in as_completed(futures):
            task, seed = futures[future]
            finished(task, seed, future.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        signal.signal(signal.SIGTERM, previous)


def _write(path: Path, text: str) -> None:
    """Write whole or not at all: an interrupted write leaves the previous file, and two
    invocations writing the same --out never share a temporary file."""
    from mjrl import atomic

    atomic.write_text(path, text)


def _screenshot(run: dict, path: Path, step: int | None) -> None:
    from mjrl.viz import screenshot as shot

    try:
        shot.screenshot(Path(run["run_dir"]) / "episodes.rrd", path, step=step, show="3d")
        print(f"screenshot: {path}")
    except Exception as exc:  # a missing Vulkan adapter must not lose the results
        print(f"screenshot of {run['task']} failed: {' '.join(str(exc).split())}",
              file=sys.stderr)


def script_exit(name: str, main, argv: list[str] | None, saved: str) -> None:
    """A bench script's entry (this one's and bench/pomdp.py's): bad input is one line
    and status 2; an interrupt (Ctrl-C or SIGTERM; train() has checkpointed its run) is
    one line naming ``saved``, the file holding the finished runs, and 128 + signal."""
    from mjrl.errors import user_error_exit

    try:
        status = user_error_exit(name, main, argv)
    except KeyboardInterrupt as exc:
        import signal

        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"{name}: interrupted by {signal.Signals(signum).name}; the finished runs "
              f"are saved in {saved}: continue with the same command and --resume",
              file=sys.stderr)
        raise SystemExit(128 + signum) from None
    raise SystemExit(status)


def _main(argv: list[str] | None = None) -> None:
    script_exit("learning", main, argv, "learning.json")


if __name__ == "__main__":
    _main()
