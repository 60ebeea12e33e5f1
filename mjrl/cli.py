"""The ``mjrl`` command: train, eval, record, export, plot, replay, tasks, bench.

User mistakes print one line ``mjrl: error: ...`` and exit with status 2.
"""

from __future__ import annotations

import argparse
import difflib
import sys
import warnings
from dataclasses import fields
from pathlib import Path

from mjrl.config import (
    SECTIONS,
    TrainConfig,
    coerce,
    describe_algorithm,
    fit_task_defaults,
    for_task,
    is_run_config,
    load_toml,
    npg_ignores_lr,
    read_toml,
)
from mjrl.errors import (
    ConfigError,
    ExportError,
    MjrlError,
    RecordingError,
    TrainingInterrupted,
    user_error_exit,
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, status 2, no usage dump
        self.exit(2, f"mjrl: error: {message}{self._suggest(message)} "
                  f"(see `{self.prog} --help`)\n")

    def _suggest(self, message: str) -> str:
        """Name the closest known option for an unrecognized ``--flag``."""
        if not message.startswith("unrecognized arguments:"):
            return ""
        known = set(self._option_string_actions)
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    known.update(sub._option_string_actions)
        hints = []
        for word in message.split(":", 1)[1].split():
            flag = word.split("=", 1)[0]
            close = difflib.get_close_matches(flag, sorted(known), n=1) if flag[:2] == "--" else []
            if close:
                hints.append(f"{close[0]} instead of {flag}")
        return f"; did you mean {', '.join(hints)}?" if hints else ""


def _add_config_flags(p: argparse.ArgumentParser) -> None:
    """One flag per `TrainConfig` option, in an argument group per section."""
    defaults = TrainConfig()
    groups = {name: p.add_argument_group(f"options: {title}")
              for name, title in SECTIONS.items()}
    for f in fields(TrainConfig):
        if f.name == "task_options":  # given as repeatable --task-option KEY=VALUE
            continue
        group = groups[f.metadata["section"]]
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        shown = "the task's" if default is None else default
        help_text = f"{f.metadata.get('help', '')} (default: {shown})"
        choices = f.metadata.get("choices")
        if isinstance(default, bool):
            group.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                               default=None, help=help_text)
        else:
            metavar = ("{" + ",".join(choices) + "}" if choices
                       else "N,N" if isinstance(default, list) else f.name.upper())
            group.add_argument(flag, dest=f.name, default=None, metavar=metavar,
                               help=help_text)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mjrl", description="Policy gradients on MuJoCo tasks.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    t = sub.add_parser("train", help="train a policy (default task: cartpole-swingup)",
                       description="Train a Gaussian policy by a policy gradient: REINFORCE "
                       "(cost-to-go minus a learned baseline) with Adam by default; a task's "
                       "tuned defaults may choose GAE advantages or the natural gradient, and "
                       "the first line printed names the algorithm a run uses. Writes "
                       "config.toml, metrics.jsonl, checkpoint.pt and episodes.rrd into the "
                       "run directory. Option values come from, lowest to highest: the "
                       "defaults shown below, the task's tuned defaults (tasks/<task>.toml, "
                       "when it has one), the --config file, the flags; the run's config.toml "
                       "records the values used.")
    t.add_argument("task_name", nargs="?", metavar="TASK", help="task to train (see `mjrl tasks`)")
    t.add_argument("--config", help="TOML file of training options ([train] table)")
    t.add_argument("--out", help="run directory (default: runs/<task>-<timestamp>)")
    t.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    t.add_argument("--resume", metavar="RUN_DIR",
                   help="continue the run in RUN_DIR from its checkpoint, with its saved config "
                   "(--iterations may be raised)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--task-option", dest="task_option", action="append", metavar="KEY=VALUE",
                   help="task option, repeatable: obs=task|full|positions, obs_noise=S, "
                   "actuator_failure=P, process_noise=S, randomize.mass|damping|length=R "
                   "(replaces the config file's task_options)")
    _add_config_flags(t)

    e = sub.add_parser("eval", help="evaluate a trained run's deterministic policy")
    e.add_argument("run", help="run directory (or checkpoint.pt)")
    e.add_argument("--episodes", type=int, default=20, help="episodes K (default: 20)")
    e.add_argument("--seed", type=int, default=12345, help="seed of the initial states")

    r = sub.add_parser("record", help="record episodes of a policy into a rerun .rrd file",
                       description="Record deterministic episodes of a trained run's policy "
                       "(or of the initial policy, for a bare task name) into a rerun .rrd "
                       "file, with the run's training curves when it has metrics.jsonl.")
    r.add_argument("source", metavar="RUN_OR_TASK", help="run directory, checkpoint.pt or task")
    r.add_argument("--episodes", type=int, default=3, help="episodes N (default: 3)")
    r.add_argument("--out", help="output .rrd (default: <task>-iter<iteration>.rrd)")
    r.add_argument("--seed", type=int, default=12345, help="seed of the initial states")

    x = sub.add_parser("export", help="write a trained policy as an ONNX or TorchScript file",
                       description="Write a trained run's deterministic policy as a file that "
                       "maps raw observations (float64) to the mean action (float32), the "
                       "observation normalizer included; a time-varying policy also takes the "
                       "step, a recurrent one its memory (in and out). The file is checked "
                       "against the policy over an episode. ONNX needs the export extra: "
                       "pip install 'mjrl[export]'.")
    x.add_argument("run", help="run directory (or checkpoint.pt)")
    x.add_argument("--format", dest="fmt", choices=("onnx", "torchscript"), default="onnx",
                   help="file format (default: onnx)")
    x.add_argument("--out", help="output file (default: RUN/policy.onnx or "
                   "RUN/policy.torchscript.pt)")

    pl = sub.add_parser("plot", help="draw the learning curves of runs in one figure",
                        description="Draw the learning curves of several runs in one PNG: "
                        "from each run's metrics.jsonl, the mean over the iteration's "
                        "sampled episodes (training batch, stochastic policy) of the "
                        "benchmark score (mirrors) or the episode cost, against env steps. "
                        "Runs whose configs differ only in the seed (or in how they ran: "
                        "threads, recording, iterations) are one group, drawn as each seed, "
                        "the median and the interquartile band. Needs matplotlib.")
    pl.add_argument("runs", nargs="+", metavar="RUN",
                    help="run directories, or folders of run directories")
    pl.add_argument("--out", default="curves.png", help="output PNG (default: curves.png)")
    pl.add_argument("--metric", choices=("auto", "score", "cost"), default="auto",
                    help="score (mirrors), cost, or auto: the score when every run has "
                    "one (default: auto)")
    pl.add_argument("--title", help="figure title (default: the tasks)")

    p_replay = sub.add_parser("replay", help="open a .rrd recording, or render it headless",
                              description="Open a recording in the rerun viewer (needs a "
                              "display), or with --screenshot render one frame headless "
                              "(needs a Vulkan adapter, e.g. Debian's mesa-vulkan-drivers).")
    p_replay.add_argument("file", help="a .rrd file written by mjrl")
    p_replay.add_argument("--screenshot", metavar="PNG", help="render headless into this PNG")
    p_replay.add_argument("--step", type=int, help="control step to show (default: the last)")
    p_replay.add_argument("--show", choices=("window", "3d", "training"), default="window",
                          help="the episode's whole layout, its 3D view only, or the "
                          "training curves (default: window)")
    p_replay.add_argument("--iteration", type=int, help="recorded iteration (default: latest)")
    p_replay.add_argument("--episode", type=int, default=0, help="episode (default: 0)")
    p_replay.add_argument("--size", default="1280x720", help="image size WxH (default: 1280x720)")

    ts = sub.add_parser("tasks", help="list the available tasks")
    ts.add_argument("--task-file", help="also list the tasks defined in this Python file")

    b = sub.add_parser("bench", help="run a benchmark from bench/ (throughput, learning, "
                       "reference, peers)",
                       description="Run a benchmark script from the checkout's bench/ folder; "
                       "its own options follow the name (e.g. `mjrl bench throughput --help`).")
    b.add_argument("name", choices=["throughput", "learning", "reference", "peers"],
                   help="which benchmark")
    b.add_argument("bench_args", nargs=argparse.REMAINDER, help="options for the benchmark")
    return p


def _given_overrides(args: argparse.Namespace) -> dict:
    """The config options given as flags, coerced to their types."""
    return {f.name: coerce(f, getattr(args, f.name), origin="command line")
            for f in fields(TrainConfig) if getattr(args, f.name, None) is not None}


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """Precedence: TrainConfig defaults < tasks/<task>.toml < --config file < flags."""
    data = read_toml(args.config) if args.config else {}
    if args.config and is_run_config(args.config):
        # a run's config.toml lists every option it sets: one it leaves out is unset
        data = {**{f.name: None for f in fields(TrainConfig) if f.default is None}, **data}
    overrides = _given_overrides(args)
    if args.task_name:
        if args.task is not None and args.task != args.task_name:
            raise ConfigError(f"two tasks given: {args.task_name!r} and --task {args.task!r}")
        overrides["task"] = args.task_name
    if getattr(args, "task_option", None):
        overrides["task_options"] = args.task_option
    # the file's task and task_file choose the defaults below, so they are checked first
    given = {f.name: coerce(f, data[f.name], origin=str(args.config))
             for f in fields(TrainConfig) if f.name in ("task", "task_file") and f.name in data}
    task_file = overrides.get("task_file") or given.get("task_file") or ""
    task = overrides.get("task") or given.get("task")
    if task_file and not task:  # the file's only task, whose tuned defaults apply
        task = overrides["task"] = _only_task(task_file)
    task = str(task or TrainConfig().task)
    cfg = for_task(task, **({"task_file": task_file} if task_file else {}))
    if args.config:
        cfg = cfg.with_overrides(data, origin=str(args.config))
    cfg = fit_task_defaults(cfg.with_overrides(overrides, origin="command line"),
                            {**data, **overrides})
    source = npg_ignores_lr(cfg, overrides, [(overrides, "the command line"), (data, args.config)])
    if source:
        raise ConfigError(f"--lr has no effect with optimizer = \"npg\" (from {source}), "
                          "whose step is set by --npg-delta; give --npg-delta, or "
                          "--optimizer adam to use --lr")
    if cfg.task_file:  # recorded absolute, so `mjrl eval` finds it from anywhere
        cfg = cfg.with_overrides({"task_file": str(Path(cfg.task_file).expanduser().resolve())})
    return cfg.validate()


def _only_task(task_file: str) -> str:
    """The task a file defines, when it defines exactly one (``mjrl train --task-file f.py``)."""
    from mjrl import registry

    names = registry.load_task_file(task_file)
    if len(names) != 1:
        raise ConfigError(f"task file {task_file} defines {len(names)} tasks "
                          f"({', '.join(names)}); name one: mjrl train TASK --task-file ...")
    return names[0]
def _resume(args):
    from mjrl.train import resume

    if args.overwrite:
        raise ConfigError("--resume and --overwrite contradict each other: --resume continues "
                          f"{args.resume}, --overwrite would erase it; pass only one")
    if args.config:
        raise ConfigError("--config cannot be used with --resume: a resumed run keeps its saved "
                          f"config ({args.resume}/config.toml)")
    if args.out and args.out != args.resume:
        raise ConfigError(f"--out {args.out} differs from --resume {args.resume}: a resumed run "
                          "writes into its own directory; drop --out")
    overrides = _given_overrides(args)
    if args.task_name:
        overrides["task"] = args.task_name
    if getattr(args, "task_option", None):
        overrides["task_options"] = args.task_option
    return resume(args.resume, overrides, progress=not args.no_progress)


def _describe_saved(run_dir: str) -> str | None:
    """`describe_algorithm` of the run in ``run_dir`` (its ``config.toml``), or None
    when it has no readable one (resuming then reports what is wrong)."""
    from mjrl import registry

    try:
        cfg = load_toml(Path(run_dir) / "config.toml").validate()
        task = registry.make(cfg.task, task_file=cfg.task_file or None,
                             options=cfg.task_options)
    except MjrlError:
        return None
    return describe_algorithm(cfg, task)


def cmd_train(args) -> int:
    from mjrl import registry
    from mjrl.train import train

    if args.resume:
        algorithm = _describe_saved(args.resume)
        if algorithm is not None:
            print(f"algorithm: {algorithm}", flush=True)
        result = _resume(args)
        cfg = result.config
    else:
        cfg = config_from_args(args)
        # fail fast on an unknown or broken task, before any directory is made
        task = registry.make(cfg.task, task_file=cfg.task_file or None, options=cfg.task_options)
        print(f"algorithm: {describe_algorithm(cfg, task)}", flush=True)
        result = train(cfg, args.out, overwrite=args.overwrite, progress=not args.no_progress)
    if not result.metrics:
        print(f"run directory: {result.run_dir} (no iterations)")
        return 0
    first, last = result.metrics[0], result.metrics[-1]
    print(f"run directory: {result.run_dir}")
    print(f"mean episode cost: first iteration {first['cost_mean']:.3f}, "
          f"last iteration {last['cost_mean']:.3f} ({last['env_steps']:,} env steps, "
          f"{last['wall_seconds']:.0f} s)")
    print(f"deterministic policy over {cfg.eval_episodes} episodes: "
          f"{result.eval_cost_mean:.3f} +- {result.eval_cost_std:.3f}"
          + (f" ({result.eval_diverged} diverged)" if result.eval_diverged else ""))
    diverged = sum(int(m["diverged"]) for m in result.metrics)
    skipped = sum(bool(m["skipped_update"]) for m in result.metrics)
    print(f"diverged episodes: {diverged} of {len(result.metrics) * cfg.batch_episodes}; "
          f"skipped updates: {skipped} of {len(result.metrics)} iterations")
    if "score_mean" in last:
        print(f"{result.learner.task.benchmark} score (mean episode return): "
              f"last iteration {last['score_mean']:.3f}")
    return 0


def cmd_eval(args) -> int:
    from mjrl.checkpoint import path_of
    from mjrl.learner import evaluate, load_learner
    from mjrl.rundir import MUJOCO_LOG, mujoco_log

    if args.episodes < 1:
        raise ConfigError(f"--episodes {args.episodes} is invalid: it must be at least 1")
    _check_seed(args.seed)
    learner = load_learner(args.run)
    log = path_of(args.run).parent / MUJOCO_LOG  # beside the run's training log
    with mujoco_log(log):
        traj = evaluate(learner, args.episodes, seed=args.seed)
    cost = traj.episode_cost
    print(f"{learner.task.name}: deterministic policy (iteration {learner.iteration}) over "
          f"{args.episodes} episodes: episode cost {float(cost.mean()):.3f} "
          f"+- {float(cost.std(unbiased=False)):.3f} (mean +- std)")
    returns = learner.task.benchmark_return(cost.double().numpy(), traj.mask.sum(0).numpy())
    if returns is not None:
        print(f"{learner.task.benchmark} score (episode return): {float(returns.mean()):.3f} "
              f"+- {float(returns.std()):.3f}")
    diverged = int(traj.diverged.sum())
    if diverged:
        print(f"{diverged} of {args.episodes} episodes diverged (the physics blew up; "
              f"MuJoCo's warnings are in {log}): each counts its cost up to that step")
    return 0


def cmd_record(args) -> int:
    from pathlib import Path

    from mjrl import registry
    from mjrl.config import TrainConfig
    from mjrl.learner import build, evaluate, load_learner
    from mjrl.viz.curves import read_metrics
    from mjrl.viz.recorder import Recording

    if args.episodes < 1:
        raise ConfigError(f"--episodes {args.episodes} is invalid: it must be at least 1")
    _check_seed(args.seed)
    if args.out:
        _check_out(Path(args.out))
    source = Path(args.source)
    metrics = []
    if source.exists():
        learner = load_learner(source)
        run_dir = source if source.is_dir() else source.parent
        if (run_dir / "metrics.jsonl").is_file():
            metrics = read_metrics(run_dir / "metrics.jsonl")
    else:
        registry.make(args.source)  # an unknown name: the registry's message lists the tasks
        learner = build(TrainConfig(task=args.source))
    out = Path(args.out or f"{learner.task.name}-iter{learner.iteration}.rrd")
    if not args.out:
        _check_out(out)
    recording = Recording(out, learner.task)
    traj = evaluate(learner, args.episodes, seed=args.seed)
    recording.add_trajectories(traj, learner.iteration)
    recording.metrics = [m for m in metrics if m.get("iteration", 0) <= learner.iteration]
    try:
        recording.write()
    except OSError as exc:
        raise RecordingError(f"could not write {out}: {exc.strerror or exc}; free disk space "
                             "or choose another --out") from None
    cost = traj.episode_cost
    print(f"recorded {args.episodes} episodes of {learner.task.name} (iteration "
          f"{learner.iteration}, episode cost {float(cost.mean()):.3f} +- "
          f"{float(cost.std(unbiased=False)):.3f}) into {out} ({out.stat().st_size:,} bytes)")
    return 0


PATH_ARGUMENTS = {"config": "--config", "out": "--out", "resume": "--resume",
                  "task_file": "--task-file", "run": "RUN", "source": "RUN_OR_TASK",
                  "file": "FILE", "screenshot": "--screenshot"}


def _check_paths(args) -> None:
    """A file name with a NUL character cannot name any file (the OS refuses it)."""
    for attr, name in PATH_ARGUMENTS.items():
        value = getattr(args, attr, None)
        if isinstance(value, str) and "\x00" in value:
            raise ConfigError(f"{name} {value!r} is not a file name: it contains a NUL "
                              "character")


def _check_seed(seed: int) -> None:
    if not 0 <= seed < 2**64:
        raise ConfigError(f"--seed {seed} is invalid: it must be an integer in [0, 2**64)")


def _check_out(out: Path) -> None:
    """``--out`` names a file that can be written: not a directory, its directory
    existing (or made now) and writable. Checked before any episode is run."""
    if out.is_dir():
        raise ConfigError(f"--out {out} is a directory; give a file name, like "
                          f"{out / 'episodes.rrd'}")
    blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise ConfigError(f"--out {out} cannot be written ({blocking} is a file, not a "
                          "directory); choose another --out")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        probe = out.with_name(f".{out.name}.write-test")
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"--out {out} cannot be written ({exc.strerror or exc}); choose "
                          "another --out") from None


def cmd_export(args) -> int:
    from mjrl.checkpoint import path_of
    from mjrl.deploy import load_policy
    from mjrl.export import FORMATS, check_file, deterministic_module, export

    policy = load_policy(args.run)
    out = Path(args.out or path_of(args.run).parent / f"policy{FORMATS[args.fmt]}")
    export(policy, out, args.fmt)
    largest = check_file(out, policy)
    if not largest <= 1e-5:
        raise ExportError(f"{out} disagrees with the policy by {largest:.3g} (more than 1e-5); "
                          "please report it, with the run")
    module = deterministic_module(policy)
    print(f"exported {policy.task} ({policy.config.policy} policy, iteration "
          f"{policy.iteration}) to {out} ({out.stat().st_size:,} bytes): "
          f"{', '.join(module.inputs)} -> {', '.join(module.outputs)}; checked against the "
          f"policy's actions over an episode: largest difference {largest:.1e} (relative "
          "above 1)")
    return 0


def cmd_plot(args) -> int:
    from mjrl.viz.plots import find_runs, runs_figure

    runs = find_runs(args.runs)
    groups, metric = runs_figure(runs, args.out, args.metric, args.title)
    print(f"{metric} curves of {len(runs)} runs in {len(groups)} group(s) into {args.out}: "
          + "; ".join(f"{label} ({len(members)})" for label, members in groups.items()))
    return 0


def cmd_replay(args) -> int:
    from mjrl.viz import screenshot as shot

    if args.screenshot is None:
        for flag in ("step", "iteration"):
            if getattr(args, flag) is not None:
                raise ConfigError(f"--{flag} only applies with --screenshot")
        return shot.open_viewer(args.file)
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
        if w < 64 or h < 64:
            raise ValueError
    except ValueError:
        raise ConfigError(f"--size {args.size!r} is invalid: give WxH, e.g. 1280x720") from None
    out = shot.screenshot(args.file, args.screenshot, step=args.step, show=args.show,
                          iteration=args.iteration, episode=args.episode, size=(w, h))
    print(f"screenshot: {out}")
    return 0


def cmd_tasks(args) -> int:
    from mjrl import registry

    if args.task_file:
        registry.load_task_file(args.task_file)
    rows = [("name", "source", "obs", "act", "horizon", "dt", "mirrors")]
    for entry in registry.entries():
        try:
            info = registry.make(entry.name).info()
            rows.append((entry.name, entry.source, str(info["obs_dim"]), str(info["act_dim"]),
                         str(info["horizon"]), f"{info['dt']:g}", info["benchmark"] or "no"))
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
        if isinstance(exc.code, str):  # a message: `main` prints it, status 2
            raise
        return int(exc.code or 0)
    finally:
        sys.argv = argv
    return 0


def main(argv: list[str] | None = None) -> int:
    # A layer with zero inputs (a task that observes nothing) has no weights to draw:
    # torch says so each time one is built, which tells the user nothing.
    warnings.filterwarnings("ignore", message="Initializing zero-element tensors is a no-op",
                            category=UserWarning)
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {"train": cmd_train, "eval": cmd_eval, "record": cmd_record,
                "export": cmd_export, "plot": cmd_plot, "replay": cmd_replay,
                "tasks": cmd_tasks,
                "bench": cmd_bench}
    if args.command is None:
        args = parser.parse_args(["train", *(argv or [])])

    def command(_):
        _check_paths(args)
        return commands[args.command](args)

    try:  # a MjrlError (or a benchmark's SystemExit message) is one line, status 2
        return user_error_exit("mjrl", command)
    except TrainingInterrupted as exc:
        print(f"mjrl: {exc.message}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("mjrl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
