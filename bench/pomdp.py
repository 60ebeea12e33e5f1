"""Partial observability: memoryless, recurrent and full-state policies, trained alike.

On one task, trains over seeds with the same budget, defaults and optimizer:

* the **full-state MLP**: the task's own observation (for the swing-ups it holds the
  velocities), the reference;
* under ``obs=positions`` (the velocities hidden, so they must be inferred from the
  history): a **memoryless MLP** and a **recurrent** policy (``--recurrent``, GRU by
  default);
* under ``obs_noise=S`` (Gaussian sensor noise on every observation): the same two.

The cost always sees the true state, and each policy is evaluated (deterministic, as
`bench/learning.py` does) under the observation model it was trained with. Writes
into ``--out`` (default docs/results/):

* ``pomdp.md``: per variant the final episode cost's IQM over seeds with its 95%
  stratified-bootstrap interval, the worst seed, every seed, and the share of the
  full-state policy's improvement it recovers, (initial - final) / (initial -
  final of the full-state policy), each from the IQM over seeds; plus the command;
* ``pomdp-<task>.png``: the curves (median over seeds, interquartile band);
* ``pomdp.json``: every curve point. ``--resume`` reuses the saved runs this command
  would train identically (as ``bench/learning.py --resume``).

    python bench/pomdp.py --task pendulum-swingup --env-steps 1000000 --seeds 0-2
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import learning  # noqa: E402  (bench/learning.py: run_one, the statistics' formatting)

REFERENCE = "full state"


def variants(obs_noise: float, recurrent: str) -> list[dict]:
    """The policies and observation models compared, the reference first."""
    noise = f"noise {obs_noise:g}"
    return [
        {"label": "full state, MLP", "condition": REFERENCE, "policy": "mlp", "options": []},
        {"label": "positions only, MLP (memoryless)", "condition": "positions only",
         "policy": "mlp", "options": ["obs=positions"]},
        {"label": f"positions only, {recurrent.upper()}", "condition": "positions only",
         "policy": recurrent, "options": ["obs=positions"]},
        {"label": f"{noise}, MLP (memoryless)", "condition": noise, "policy": "mlp",
         "options": [f"obs_noise={obs_noise:g}"]},
        {"label": f"{noise}, {recurrent.upper()}", "condition": noise, "policy": recurrent,
         "options": [f"obs_noise={obs_noise:g}"]},
    ]


def run_args(args, variant: dict) -> argparse.Namespace:
    """The `bench/learning.py` arguments of one variant: the command's ``--set`` with the
    variant's policy and task options."""
    sets = [*args.set, f"policy={variant['policy']}",
            f"task_options={','.join(variant['options'])}"]
    return argparse.Namespace(set=sets, defaults=args.defaults, plain_reinforce=False,
                              eval_episodes=args.eval_episodes, threads=args.threads,
                              curve_points=args.curve_points)


def summary(runs: dict[str, list[dict]], variant_list: list[dict]) -> list[dict]:
    """Per variant: final costs, IQM and interval, initial IQM, share of the reference's
    improvement (from the IQMs)."""
    from mjrl.statistics import iqm, iqm_interval

    rows = []
    ref = runs[variant_list[0]["label"]]
    ref_final = iqm([r["curve"][-1]["cost_mean"] for r in ref])
    ref_init = iqm([r["curve"][0]["cost_mean"] for r in ref])
    for v in variant_list:
        rs = runs.get(v["label"], [])
        if not rs:
            continue
        final = [r["curve"][-1]["cost_mean"] for r in rs]
        init = iqm([r["curve"][0]["cost_mean"] for r in rs])
        mid, low, high = iqm_interval(final)
        gain = ref_init - ref_final
        rows.append({**v, "final": final, "iqm": mid, "low": low, "high": high,
                     "initial": init,
                     "share": (init - mid) / gain if gain > 0 else float("nan")})
    return rows


def table(runs: dict[str, list[dict]], variant_list: list[dict], command: str, task: str,
          seeds: list[int]) -> str:
    from mjrl.config import TrainConfig, describe_algorithm

    num = learning._num
    first = next(rs[0] for rs in runs.values() if rs)
    cfg = TrainConfig().with_overrides({k: v for k, v in first["config"].items()
                                        if k in TrainConfig.__dataclass_fields__})
    from mjrl import registry

    lines = [
        f"# Partial observability: {task}", "",
        f"Reproduce with (from the repository root): `{command}`", "",
        f"Every policy trains with the same defaults, budget and seeds ({len(seeds)} seeds: "
        f"{', '.join(map(str, seeds))}): {describe_algorithm(cfg, registry.make(task))}. "
        "Only the policy class and the observation model differ. The cost always sees the "
        "true state. Final episode cost = the deterministic policy's (mean action) mean "
        "over the evaluation episodes, under the observation model it trained with (lower "
        "is better). IQM over seeds [95% stratified-bootstrap interval]; share of the "
        "full-state gain = (initial - final) / (initial - final of the full-state MLP), "
        "from the IQMs.", "",
        "| observation | policy | env steps | wall-clock (s) | final episode cost IQM "
        "[95% CI] | worst seed | each seed | share of the full-state gain |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in summary(runs, variant_list):
        rs = runs[row["label"]]
        policy = row["label"].split(", ", 1)[1]
        lines.append(
            f"| {row['condition']} | {policy} | {learning._steps(rs)} | {learning._wall(rs)} "
            f"| {num(row['iqm'])} [{num(row['low'])}, {num(row['high'])}] "
            f"| {num(max(row['final']))} | {', '.join(num(v) for v in row['final'])} "
            f"| {row['share']:.2f} |")
    made = sorted({learning._software_text(r.get("software"))
                   for rs in runs.values() for r in rs})
    lines += ["", f"Curves: `pomdp-{task}.png`; raw points: `pomdp.json`. Made with "
              f"{'; '.join(made)}.", ""]
    return "\n".join(lines)


def plot(runs: dict[str, list[dict]], variant_list: list[dict], task: str, path: Path) -> None:
    """One panel per partial observation model, each with the full-state reference."""
    from mjrl.viz import plots

    plt = plots.pyplot()
    conditions = [c for c in dict.fromkeys(v["condition"] for v in variant_list)
                  if c != REFERENCE]
    fig, axes = plt.subplots(1, len(conditions), figsize=(6 * len(conditions), 4), dpi=100,
                             squeeze=False, sharey=True)
    colors = {"mlp": "tab:red", "ref": "black"}
    for ax, condition in zip(axes[0], conditions, strict=True):
        shown = [variant_list[0], *[v for v in variant_list if v["condition"] == condition]]
        for v in shown:
            rs = runs.get(v["label"])
            if not rs:
                continue
            n = min(len(r["curve"]) for r in rs)
            x = np.mean([[p["env_steps"] for p in r["curve"][:n]] for r in rs], axis=0)
            y = np.array([[p["cost_mean"] for p in r["curve"][:n]] for r in rs])
            q25, q50, q75 = np.percentile(y, [25, 50, 75], axis=0)
            color = (colors["ref"] if v["condition"] == REFERENCE
                     else colors.get(v["policy"], "tab:blue"))
            ax.fill_between(x, q25, q75, color=color, alpha=0.2, lw=0)
            ax.plot(x, q50, lw=2, color=color, label=f"{v['label']} (median of {len(rs)})")
        ax.set_title(f"{task}: {condition}")
        ax.set_xlabel("env steps")
        ax.set_ylabel("episode cost (deterministic policy)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bench/pomdp.py", description=__doc__.split("\n")[0])
    p.add_argument("--task", default="pendulum-swingup", help="the task (default: "
                   "pendulum-swingup)")
    p.add_argument("--env-steps", type=int, default=1000000,
                   help="env-step budget of every run (default: 1000000)")
    p.add_argument("--seeds", default="0-2", help="seeds, e.g. 0,1,2 or 0-4 (default: 0-2)")
    p.add_argument("--obs-noise", type=float, default=0.3,
                   help="the sensor noise's standard deviation (default: 0.3)")
    p.add_argument("--recurrent", choices=("gru", "lstm"), default="gru",
                   help="the recurrent policy (default: gru)")
    p.add_argument("--defaults", default="bench/reinforce", metavar="DIR",
                   help="defaults DIR/<task>.toml as bench/learning.py --defaults; 'none' = "
                   "the built-in ones (default: bench/reinforce, REINFORCE with Adam)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config option for every run, repeatable")
    p.add_argument("--out", default="docs/results", help="output folder (default: "
                   "docs/results)")
    p.add_argument("--runs-dir", default="runs/bench-pomdp",
                   help="where the run directories go (default: runs/bench-pomdp)")
    p.add_argument("--eval-episodes", type=int, default=10,
                   help="deterministic evaluation episodes per curve point (default: 10)")
    p.add_argument("--curve-points", type=int, default=10,
                   help="evaluations per run after the initial one (default: 10)")
    p.add_argument("--threads", type=int, default=0, help="simulator threads; 0 = all cores")
    p.add_argument("--resume", action="store_true",
                   help="reuse the runs in --out's pomdp.json that this command would train "
                   "identically, and train the rest")
    return p


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    seeds = learning._ints(args.seeds, "--seeds")
    if args.obs_noise <= 0:
        raise SystemExit(f"pomdp: --obs-noise {args.obs_noise} is invalid: it must be > 0")
    for kv in args.set:
        if "=" not in kv:
            raise SystemExit(f"pomdp: --set {kv!r} is invalid: give KEY=VALUE")
    variant_list = variants(args.obs_noise, args.recurrent)
    from mjrl import registry

    registry.make(args.task)
    want = {}  # every run's config, checked before anything runs
    for v in variant_list:
        for seed in seeds:
            cfg = learning.run_config(args.task, args.env_steps, seed, run_args(args, v),
                                      record=seed == seeds[0])
            want[v["label"], seed] = json.loads(json.dumps(cfg.__dict__))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = " ".join(["python bench/pomdp.py",
                        *map(shlex.quote, [a for a in argv if a != "--resume"])])
    saved_path = out / "pomdp.json"
    carried = {}
    if args.resume and saved_path.exists():
        saved = json.loads(saved_path.read_text())
        carried = {(label, r["seed"]): r for label, rs in saved["runs"].items() for r in rs
                   if len(r["curve"]) == args.curve_points + 1}
    here = learning.software()
    runs: dict[str, list[dict]] = {}
    reused, t0 = 0, time.perf_counter()
    for i, v in enumerate(variant_list):
        runs[v["label"]] = []
        for seed in seeds:
            old = carried.get((v["label"], seed))
            if (old is not None and learning._same_run(old["config"], want[v["label"], seed])
                    and old.get("software") == here):
                r, reused = old, reused + 1
            else:
                r = learning.run_one(args.task, args.env_steps, seed, run_args(args, v),
                                     Path(args.runs_dir) / f"v{i}-{v['policy']}-seed{seed}",
                                     record=seed == seeds[0])
            c = r["curve"]
            print(f"{v['label']} seed {seed}: {r['env_steps']:,} env steps, "
                  f"{r['train_seconds']:.0f} s, cost {c[0]['cost_mean']:.3f} -> "
                  f"{c[-1]['cost_mean']:.3f}", flush=True)
            runs[v["label"]].append(r)
            learning._write(saved_path, json.dumps({"command": command, "runs": runs},
                                                   indent=1))
        text = table(runs, variant_list, command, args.task, seeds)
        if reused:
            text += (f"{reused} runs were carried over from an earlier invocation "
                     "(`--resume`: each is a run this command trains identically).\n")
        done = i == len(variant_list) - 1
        text += (f"Wall-clock of the invocation: {time.perf_counter() - t0:.0f} s.\n" if done
                 else f"Incomplete: {i + 1} of {len(variant_list)} variants done so far.\n")
        learning._write(out / "pomdp.md", text)
        plot(runs, variant_list, args.task, out / f"pomdp-{args.task}.png")
    print(text)
    return runs


def _main(argv: list[str] | None = None) -> None:
    learning.script_exit("pomdp", main, argv, "pomdp.json")


if __name__ == "__main__":
    _main()
