"""Every command the README shows runs.

The README's ```bash blocks are split into commands (one per line, comments dropped)
and its ```python blocks are taken whole. `COMMANDS` says how the test runs each
command: as written, or with a tiny budget, a temporary run directory or a fixture's
file in place of a placeholder; a command that needs a display, a network, a cluster
or an install is listed with the reason it is skipped. `PYTHON` does the same for the
Python blocks. A README command or block that the tables do not cover fails the test,
and so does a table entry that the README no longer shows, so neither goes stale.
"""

import os
import re
import runpy
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from mjrl import cli

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

TINY = ("--iterations 2 --batch-episodes 2 --horizon 20 --eval-episodes 1 "
        "--record-episodes 1 --threads 1 --no-progress")
TRAIN = f"{TINY} --out {{out}}"  # every training command writes to its own directory
HOVER_FILE = "examples/plugin_example/mjrl_hover/__init__.py"


@dataclass(frozen=True)
class Run:
    """Run ``command`` (placeholders: {run}, {rrd}, {hc}: the half-cheetah run, {out})
    in the workspace.

    ``process``: in a fresh interpreter, for commands that leave global state behind
    (a task file's registration, a Ray cluster); else in this process."""

    command: str
    process: bool = False


@dataclass(frozen=True)
class Skip:
    reason: str


COMMANDS = {
    'pip install -e ".[dev]"': Skip("installs packages from the network"),
    "mjrl train": Run(f"mjrl train {TRAIN}"),
    "mjrl train --optimizer adam --gae-lambda 1":
        Run(f"mjrl train --optimizer adam --gae-lambda 1 {TRAIN}"),
    "mjrl tasks": Run("mjrl tasks"),
    "mjrl train point-mass-reach --iterations 100 --lr 0.01 --seed 3":
        Run(f"mjrl train point-mass-reach --iterations 100 --lr 0.01 --seed 3 {TRAIN}"),
    "mjrl train --config my.toml --out runs/exp1":  # my.toml: written by the workspace
        Run(f"mjrl train --config my.toml --out runs/exp1 {TINY}"),
    "mjrl train --help": Run("mjrl train --help"),
    "mjrl eval runs/cartpole-swingup-<timestamp> --episodes 10":
        Run("mjrl eval {run} --episodes 2"),
    "mjrl train --resume runs/cartpole-swingup-<timestamp> --iterations 400":
        Run("mjrl train --resume {run} --iterations 3 --no-progress"),
    "mjrl train --policy lstm": Run(f"mjrl train --policy lstm {TRAIN}"),
    "mjrl train --estimator total --discount-from start --optimizer sgd --lr 1e-3":
        Run(f"mjrl train --estimator total --discount-from start --optimizer sgd --lr 1e-3 "
            f"{TRAIN}"),
    "mjrl train --optimizer adam --noise-correlation 0.9":
        Run(f"mjrl train --optimizer adam --noise-correlation 0.9 {TRAIN}"),
    "mjrl train --optimizer adam --log-std-lr 0.01":
        Run(f"mjrl train --optimizer adam --log-std-lr 0.01 {TRAIN}"),
    "mjrl train --record-every 20": Run(f"mjrl train --record-every 1 {TRAIN}"),
    "mjrl record runs/cartpole-swingup-<timestamp> --episodes 5 --out best.rrd":
        Run("mjrl record {run} --episodes 2 --out {out}.rrd"),
    "mjrl export runs/half-cheetah-<timestamp> --format onnx":
        Run("mjrl export {hc} --format onnx --out {out}.onnx"),
    "mjrl export runs/half-cheetah-<timestamp> --format torchscript":
        Run("mjrl export {hc} --format torchscript --out {out}.pt"),
    "mjrl plot runs/compare/* --out curves.png":  # the shell's glob: the two tiny runs
        Run("mjrl plot {run} {hc} --out {out}.png"),
    "mjrl replay best.rrd": Skip("opens the rerun viewer: needs a display"),
    "mjrl replay best.rrd --screenshot shot.png --step 120":  # the tiny run has 20 steps
        Run("mjrl replay {rrd} --screenshot {out}.png --step 10"),
    "mjrl train cartpole-swingup --task-option obs=positions --task-option obs_noise=0.05":
        Run("mjrl train cartpole-swingup --task-option obs=positions "
            f"--task-option obs_noise=0.05 {TRAIN}"),
    "pip install ./examples/plugin_example": Skip("installs a package"),
    "mjrl train hover --iterations 30":  # the installed plugin's task, from its file
        Run(f"mjrl train hover --task-file {HOVER_FILE} --iterations 30 {TRAIN}",
            process=True),
    f"mjrl train hover --task-file {HOVER_FILE}":
        Run(f"mjrl train hover --task-file {HOVER_FILE} {TRAIN}", process=True),
    "mjrl train gym:InvertedPendulum-v5 --iterations 50":
        Run(f"mjrl train gym:InvertedPendulum-v5 --iterations 50 {TRAIN}"),
    "mjrl train dmc:cartpole-balance": Run(f"mjrl train dmc:cartpole-balance {TRAIN}"),
    "mjrl train --backend ray --workers 2":
        Run(f"mjrl train --backend ray --workers 2 {TRAIN}", process=True),
    "mjrl train --backend ray --address HEAD:6379":
        Skip("needs a Ray cluster at HEAD:6379"),
    "mjrl bench throughput --quick":  # --quick is still 0.5 s per method and repeat
        Run("mjrl bench throughput --tasks cartpole --n 8 --repeats 1 --seconds 0.05 "
            "--no-scaling --no-engines --no-ended --no-turns"),
    "python bench/learning.py --tasks reacher --env-steps 100000 --seeds 0,1,2":
        Run("python bench/learning.py --tasks reacher --env-steps 400 --seeds 0 "
            "--curve-points 1 --eval-episodes 1 --out {out} --runs-dir {out}-runs"),
    "pytest -q": Skip("the test suite itself, which this file is part of"),
}

# Python blocks: a line that identifies the block -> (README text, text the test runs).
PYTHON = {
    'config = for_task("pendulum-swingup", iterations=50)':
        [("iterations=50", "iterations=2, batch_episodes=2, horizon=20, eval_episodes=1, "
                           "record_episodes=1, threads=1")],
    'env = gymnasium.make("mjrl/cartpole-swingup-v0")': [],
    'policy = mjrl.load_policy("runs/half-cheetah-<timestamp>")':
        [("runs/half-cheetah-<timestamp>", "runs/half-cheetah-tiny")],
}


def readme_blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", README.read_text(), re.M | re.S)


def readme_commands() -> list[str]:
    commands = []
    for block in readme_blocks("bash"):
        for line in block.splitlines():
            command = re.sub(r"\s+#.*$", "", line).strip()
            if command and not command.startswith("#"):
                commands.append(command)
    return commands


def python_key(block: str) -> str:
    keys = [key for key in PYTHON if key in block]
    assert len(keys) == 1, f"README python block not covered by PYTHON:\n{block}"
    return keys[0]


def test_every_readme_command_is_covered_and_every_entry_is_used():
    shown = readme_commands()
    assert shown, "no ```bash blocks found in README.md"
    assert len(shown) == len(set(shown)), "a README command appears twice"
    missing = [c for c in shown if c not in COMMANDS]
    stale = [c for c in COMMANDS if c not in shown]
    assert not missing, f"README commands with no entry in COMMANDS: {missing}"
    assert not stale, f"COMMANDS entries the README no longer shows: {stale}"
    blocks = readme_blocks("python")
    assert sorted(python_key(b) for b in blocks) == sorted(PYTHON)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A working directory as a user's checkout would have it: the repository's
    examples/ and bench/, a config file, a tiny trained default run (standing in
    for runs/cartpole-swingup-<timestamp>) with its recording, and a tiny half-cheetah
    run (for runs/half-cheetah-<timestamp>)."""
    home = tmp_path_factory.mktemp("readme")
    for name in ("examples", "bench"):
        (home / name).symlink_to(ROOT / name)
    (home / "my.toml").write_text('[train]\ntask = "point-mass-reach"\nseed = 3\n')
    cwd = os.getcwd()
    os.chdir(home)
    try:
        assert cli.main(["train", *TINY.split(), "--out", "runs/cartpole-swingup-tiny"]) == 0
        assert cli.main(["train", "half-cheetah", *TINY.split(), "--record-episodes", "0",
                         "--out", "runs/half-cheetah-tiny"]) == 0
    finally:
        os.chdir(cwd)
    return home


def run_in_process(argv: list[str]) -> int:
    if argv[0] == "mjrl":
        try:
            return cli.main(argv[1:])
        except SystemExit as exc:  # --help
            return exc.code or 0
    assert argv[0] == "python" and argv[1].startswith("bench/"), argv
    saved = sys.argv
    sys.argv = argv[1:]
    try:
        runpy.run_path(argv[1], run_name="__main__")
    except SystemExit as exc:
        return exc.code or 0
    finally:
        sys.argv = saved
    return 0


@pytest.mark.parametrize("command", list(COMMANDS))
def test_readme_command_runs(command, workspace, tmp_path, monkeypatch, capfd):
    how = COMMANDS[command]
    if isinstance(how, Skip):
        pytest.skip(how.reason)
    run = workspace / "runs" / "cartpole-swingup-tiny"
    text = how.command.format(run=run, rrd=run / "episodes.rrd", out=tmp_path / "out",
                              hc=workspace / "runs" / "half-cheetah-tiny")
    argv = shlex.split(text)
    monkeypatch.chdir(workspace)
    if how.process:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        mjrl = [sys.executable, "-m", "mjrl.cli"] if argv[0] == "mjrl" else [sys.executable]
        proc = subprocess.run([*mjrl, *argv[1:]], cwd=workspace, env=env, text=True,
                              capture_output=True, timeout=300)
        status, err = proc.returncode, proc.stderr
    else:
        status = run_in_process(argv)
        err = capfd.readouterr().err
    if (status == 2 and "Vulkan" in err and "--screenshot" in argv
            and os.environ.get("CI") != "true"):
        pytest.skip("no Vulkan adapter for the headless screenshot")
    assert status == 0, f"{text!r} exited {status}:\n{err[-2000:]}"


@pytest.mark.parametrize("key", list(PYTHON))
def test_readme_python_block_runs(key, workspace, monkeypatch):
    (block,) = [b for b in readme_blocks("python") if key in b]
    for readme_text, test_text in PYTHON[key]:
        assert readme_text in block, f"{readme_text!r} is no longer in the block"
        block = block.replace(readme_text, test_text)
    monkeypatch.chdir(workspace)
    exec(compile(block, "README.md", "exec"), {"__name__": "readme"})

