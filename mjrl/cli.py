"""The ``mjrl`` command: train, eval, tasks, bench.

User mistakes print one line ``mjrl: error: ...`` and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields

from mjrl.config import TrainConfig, coerce, load_toml
from mjrl.errors import ConfigError, MjrlError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, status 2, no usage dump
        self.exit(2, f"mjrl: error: {message} (see `{self.prog} --help`)\n")


def _add_config_flags(p: argparse.ArgumentParser) -> None:
    defaults = TrainConfig()
    for f in fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        help_text = f"{f.metadata.get('help', '')} (default: {default})"
        if isinstance(default, bool):
            p.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                           default=None, help=help_text)
        else:
            metavar = "N,N" if isinstance(default, list) else f.name.upper()
            p.add_argument(flag, dest=f.name, default=None, metavar=metavar, help=help_text)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mjrl", description="Policy gradients on MuJoCo tasks.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    t = sub.add_parser("train", help="train a policy (default task: cartpole-swingup)",
                       description="Train a Gaussian MLP policy with REINFORCE and a learned "
                       "value baseline. Writes config.toml, metrics.jsonl, checkpoint.pt and "
                       "episodes.rrd into the run directory.")
    t.add_argument("task_name", nargs="?", metavar="TASK", help="task to train (see `mjrl tasks`)")
    t.add_argument("--config", help="TOML file of training options ([train] table)")
    t.add_argument("--out", help="run directory (default: runs/<task>-<timestamp>)")
    t.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_config_flags(t)

    e = sub.add_parser("eval", help="evaluate a trained run's deterministic policy")
    e.add_argument("run", help="run directory (or checkpoint.pt)")
    e.add_argument("--episodes", type=int, default=20, help="episodes K (default: 20)")
    e.add_argument("--seed", type=int, default=12345, help="seed of the initial states")

    sub.add_parser("tasks", help="list the available tasks")

    b = sub.add_parser("bench", help="run a benchmark from bench/ (throughput)",
                       description="Run a benchmark script from the checkout's bench/ folder; "
                       "its own options follow the name (e.g. `mjrl bench throughput --help`).")
    b.add_argument("name", choices=["throughput"], help="which benchmark")
    b.add_argument("bench_args", nargs=argparse.REMAINDER, help="options for the benchmark")
    return p


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    cfg = load_toml(args.config) if args.config else TrainConfig()
    overrides = {}
    by_name = {f.name: f for f in fields(TrainConfig)}
    for name, f in by_name.items():
        value = getattr(args, name, None)
        if value is not None:
            overrides[name] = coerce(f, value, origin="command line")
    if args.task_name:
        if args.task is not None and args.task != args.task_name:
            raise ConfigError(f"two tasks given: {args.task_name!r} and --task {args.task!r}")
        overrides["task"] = args.task_name
    return cfg.with_overrides(overrides, origin="command line").validate()


def cmd_train(args) -> int:
    from mjrl import registry
    from mjrl.train import train

    cfg = config_from_args(args)
    registry.make(cfg.task)  # fail fast on an unknown task, before any directory is made
    result = train(cfg, args.out, overwrite=args.overwrite, progress=not args.no_progress)
    first, last = result.metrics[0], result.metrics[-1]
    print(f"run directory: {result.run_dir}")
    print(f"mean episode cost: first iteration {first['cost_mean']:.3f}, "
          f"last iteration {last['cost_mean']:.3f} ({last['env_steps']:,} env steps, "
          f"{last['wall_seconds']:.0f} s)")
    print(f"deterministic policy over {cfg.eval_episodes} episodes: "
          f"{result.eval_cost_mean:.3f} +- {result.eval_cost_std:.3f}")
    return 0


def cmd_eval(args) -> int:
    from mjrl.train import evaluate, load_learner

    if args.episodes < 1:
        raise ConfigError(f"--episodes {args.episodes} is invalid: it must be at least 1")
    learner = load_learner(args.run)
    traj = evaluate(learner, args.episodes, seed=args.seed)
    cost = traj.episode_cost
    print(f"{learner.task.name}: deterministic policy (iteration {learner.iteration}) over "
          f"{args.episodes} episodes: episode cost {float(cost.mean()):.3f} "
          f"+- {float(cost.std(unbiased=False)):.3f} (mean +- std)")
    return 0


def cmd_tasks(args) -> int:
    from mjrl import registry

    rows = [("name", "source", "obs", "act", "horizon", "dt", "benchmark")]
    for entry in registry.entries():
        try:
            info = entry.cls().info()
            rows.append((entry.name, entry.source, str(info["obs_dim"]), str(info["act_dim"]),
                         str(info["horizon"]), f"{info['dt']:g}", info["benchmark"] or "-"))
        except Exception as exc:  # a broken task must not break the listing
            rows.append((entry.name, entry.source, "?", "?", "?", "?",
                         f"BROKEN: {' '.join(str(exc).split())}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    for msg in registry.broken_plugins().values():
        print(f"BROKEN: {msg}")
    return 0


def cmd_bench(args) -> int:
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "bench" / f"{args.name}.py"
    if not script.exists():
        raise MjrlError(f"benchmark script {script} not found; the benchmarks ship with a "
                        "source checkout: install it with `pip install -e .` and run from there")
    argv = sys.argv
    sys.argv = [str(script), *args.bench_args]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    finally:
        sys.argv = argv
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {"train": cmd_train, "eval": cmd_eval, "tasks": cmd_tasks, "bench": cmd_bench}
    if args.command is None:
        args = parser.parse_args(["train", *(argv or [])])
    try:
        return commands[args.command](args)
    except MjrlError as exc:
        print(f"mjrl: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mjrl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
