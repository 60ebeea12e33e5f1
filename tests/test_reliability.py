"""Bad input and faults: each case gives one clear line, status 2, and loses nothing.

Most cases drive ``mjrl.cli.main`` in-process (what the ``mjrl`` command
runs), which is much faster than a subprocess per case; test_cli.py and
test_resume.py run the real command. docs/reliability.md lists every case.
"""

import errno
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

import mjrl.atomic
import mjrl.reinforce
import mjrl.tasks.pendulum
from mjrl import checkpoint, cli, registry
from mjrl.config import TrainConfig
from mjrl.errors import (
    CheckpointError,
    ConfigError,
    PluginError,
    RunDirError,
    TrainingError,
    UnknownTaskError,
)
from mjrl.learner import load_learner
from mjrl.seeding import EpisodeSeeds
from mjrl.tasks.pendulum import PendulumSwingup
from mjrl.train import Callback, _postfix, resume, train

TINY = ["--iterations", "2", "--batch-episodes", "4", "--horizon", "20", "--threads", "1",
        "--eval-episodes", "2", "--record-episodes", "0", "--no-progress"]


def tiny(**kw) -> TrainConfig:
    base = dict(task="pendulum-swingup", iterations=2, batch_episodes=4, horizon=20, threads=1,
                eval_episodes=2, record_episodes=0)
    return TrainConfig(**{**base, **kw})


@pytest.fixture
def mjrl_main(tmp_path, monkeypatch, capsys):
    """Run ``mjrl ARGS`` in-process in tmp_path; returns (status, stderr lines)."""
    monkeypatch.chdir(tmp_path)

    def run(*args):
        capsys.readouterr()
        try:
            code = cli.main([str(a) for a in args])
        except SystemExit as exc:  # argparse's own errors
            code = exc.code
        err = capsys.readouterr().err
        return code, [line for line in err.splitlines() if line.strip()]

    return run


def one_line_error(result, *needles):
    code, lines = result
    assert code == 2, (code, lines)
    assert len(lines) == 1, lines
    assert lines[0].startswith("mjrl: error: ")
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


# --- test tasks ---------------------------------------------------------------------

PENDULUM_XML = str(Path(mjrl.tasks.pendulum.__file__).with_name("pendulum.xml"))


class DivergingPendulum(PendulumSwingup):
    """Episodes starting at theta > 0 (about half) get a velocity beyond
    MuJoCo's limit (1e10). Decided per episode: training draws each episode's
    start on its own (mjrl.seeding), so a batch position like [::4] is not seen."""

    name = "test-diverging-pendulum"
    xml = PENDULUM_XML

    def initial_state(self, rng, n):
        qpos, qvel = super().initial_state(rng, n)
        qvel[qpos[:, 0] > 0.0] = 1e12
        return qpos, qvel


class NaNObservationPendulum(PendulumSwingup):
    """observe() turns NaN for one episode from the 5th control step on."""

    name = "test-nan-observation"
    xml = PENDULUM_XML

    def observe(self, state):
        obs = super().observe(state)
        if state.step >= 5:
            obs[1, 2] = np.nan
        return obs


class ResizablePendulum(PendulumSwingup):
    """A plugin whose observation grows between training and loading."""

    name = "test-resizable-pendulum"
    xml = PENDULUM_XML
    extra = 0

    def observe(self, state):
        obs = super().observe(state)
        return np.concatenate([obs, np.zeros((state.n, type(self).extra))], axis=1)


@pytest.fixture(autouse=True)
def _test_tasks():
    # Per test, not at import: other tests reset the registry (registry.reset()).
    for cls in (DivergingPendulum, NaNObservationPendulum, ResizablePendulum):
        registry.register(cls, source="test")


# --- bad input: tasks, options, values, TOML, keys ----------------------------------

def test_unknown_task_suggests_closest(mjrl_main, tmp_path):
    line = one_line_error(mjrl_main("train", "cartpole-swingupp", *TINY),
                          "unknown task 'cartpole-swingupp'", "Did you mean 'cartpole-swingup'")
    assert "Known tasks:" in line
    assert not (tmp_path / "runs").exists()  # nothing created


def test_unknown_option_suggests_closest(mjrl_main):
    one_line_error(mjrl_main("train", "--iterashuns", "3"),
                   "unrecognized arguments: --iterashuns", "did you mean --iterations")
    one_line_error(mjrl_main("train", "--batch-episods=4", "--lrr", "0.1"),
                   "--lr instead of --lrr", "--batch-episodes instead of --batch-episods")


@pytest.mark.parametrize("flag,value,needles", [
    ("--lr", "-0.01", ["lr = -0.01 is invalid", "positive"]),
    ("--lr", "nan", ["lr = nan is invalid", "finite"]),
    ("--batch-episodes", "0", ["batch_episodes = 0 is invalid", "at least 1"]),
    ("--iterations", "0", ["iterations = 0 is invalid", "at least 1"]),
    ("--eval-episodes", "0", ["eval_episodes = 0 is invalid", "at least 1"]),
    ("--discount", "1.5", ["discount = 1.5 is invalid", "[0, 1]"]),
    ("--discount", "-0.5", ["discount = -0.5 is invalid", "[0, 1]", "unset for the task's"]),
    ("--horizon", "-3", ["horizon = -3 is invalid", "at least 1", "unset for the task's"]),
    ("--horizon", "2.5", ["horizon = '2.5' is not a valid int", 'horizon = "task"']),
    ("--seed", "-1", ["seed = -1 is invalid", "0 or more"]),
    ("--checkpoint-every", "0", ["checkpoint_every = 0 is invalid", "at least 1"]),
    ("--max-skipped-updates", "0", ["max_skipped_updates = 0 is invalid", "at least 1"]),
    ("--iterations", "abc", ["iterations = 'abc' is not a valid int", "iterations = 150"]),
    ("--hidden", "64,x", ["hidden = ", "not a valid list", "hidden = [64, 64]"]),
    ("--activation", "sigmoid", ["activation = 'sigmoid' is invalid", "tanh, relu, elu"]),
])
def test_value_out_of_range(mjrl_main, tmp_path, flag, value, needles):
    # point-mass-reach trains with Adam, so --lr is a value it uses
    one_line_error(mjrl_main("train", "point-mass-reach", *TINY, flag, value), *needles)
    assert not (tmp_path / "runs").exists()


def test_unset_horizon_and_discount_are_the_tasks_values():
    from mjrl.learner import build

    learner = build(tiny(horizon=None, discount=None))
    assert learner.horizon == PendulumSwingup.horizon
    assert learner.discount == PendulumSwingup.discount
    assert build(tiny(horizon=7, discount=0.5)).horizon == 7
    # "task" in a file or on the command line, and the sentinels older configs and
    # checkpoints wrote for it (horizon 0, discount -1), are unset too
    for horizon, discount in (("task", "task"), (0, -1.0), ("0", "-1")):
        cfg = tiny().with_overrides({"horizon": horizon, "discount": discount})
        assert (cfg.horizon, cfg.discount) == (None, None)
    with pytest.raises(ConfigError, match="unset for the task's"):
        TrainConfig(discount=-1.0).validate()  # the Python API takes None


def test_eval_episodes_zero(mjrl_main):
    one_line_error(mjrl_main("eval", "run", "--episodes", "0"), "--episodes 0", "at least 1")


def test_malformed_toml(mjrl_main, tmp_path):
    (tmp_path / "broken.toml").write_text("[train]\niterations = = 3\n")
    one_line_error(mjrl_main("train", "--config", "broken.toml"),
                   "broken.toml is not valid TOML", "line 2")
    one_line_error(mjrl_main("train", "--config", "missing.toml"),
                   "config file missing.toml does not exist")
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00")
    one_line_error(mjrl_main("train", "--config", "binary.toml"), "binary.toml cannot be read")


def test_unknown_config_key_suggests_closest(mjrl_main, tmp_path):
    (tmp_path / "typo.toml").write_text("[train]\niteration = 3\n")
    one_line_error(mjrl_main("train", "--config", "typo.toml"),
                   "unknown config key 'iteration'", "did you mean 'iterations'?")
    (tmp_path / "types.toml").write_text('[train]\nlr = "fast"\n')
    one_line_error(mjrl_main("train", "--config", "types.toml"), "lr = 'fast' is not a valid float")
    with pytest.raises(ConfigError, match="did you mean 'batch_episodes'"):
        TrainConfig().with_overrides({"batch_episode": 4})


# --- bad input: checkpoints ---------------------------------------------------------

@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("trained") / "run"
    train(tiny(checkpoint_every=1), run, progress=False)
    return run


def test_checkpoint_missing(mjrl_main, tmp_path):
    one_line_error(mjrl_main("eval", "nowhere"), "checkpoint nowhere", "does not exist",
                   "mjrl train")
    (tmp_path / "empty-run").mkdir()
    one_line_error(mjrl_main("train", "--resume", "empty-run"),
                   "cannot resume empty-run: it has no checkpoint.pt", "--overwrite")
    one_line_error(mjrl_main("train", "--resume", "nowhere"),
                   "cannot resume nowhere: no such run directory")


def test_checkpoint_truncated(mjrl_main, tmp_path, trained_run):
    data = (trained_run / "checkpoint.pt").read_bytes()
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "checkpoint.pt").write_bytes(data[: len(data) // 2])
    for args in (("eval", "half"), ("train", "--resume", "half")):
        one_line_error(mjrl_main(*args), "checkpoint.pt is unreadable", "truncated",
                       "resume from an intact copy")
    (tmp_path / "empty.pt").write_bytes(b"")
    one_line_error(mjrl_main("eval", "empty.pt"), "empty.pt is unreadable")


def test_checkpoint_from_newer_format(mjrl_main, tmp_path, trained_run):
    payload = checkpoint.load(trained_run)
    payload["format_version"] = checkpoint.FORMAT_VERSION + 1
    torch.save(payload, tmp_path / "future.pt")
    one_line_error(mjrl_main("eval", "future.pt"), "format version 2", "newer than this mjrl",
                   "upgrade mjrl")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    one_line_error(mjrl_main("eval", "foreign.pt"), "not an mjrl checkpoint")


def test_checkpoint_from_task_with_other_sizes(mjrl_main, tmp_path, monkeypatch):
    train(tiny(task=ResizablePendulum.name), tmp_path / "run", progress=False)
    monkeypatch.setattr(ResizablePendulum, "extra", 2)
    with pytest.raises(CheckpointError, match="observation/action sizes 3/1"):
        load_learner(tmp_path / "run")
    one_line_error(mjrl_main("eval", "run"), "test-resizable-pendulum", "now has 5/1",
                   "the task changed since training", "retrain")


def test_checkpoint_with_damaged_contents(mjrl_main, tmp_path, trained_run):
    payload = checkpoint.load(trained_run)
    del payload["policy"]
    torch.save(payload, tmp_path / "nopolicy.pt")
    one_line_error(mjrl_main("eval", "nopolicy.pt"), "does not fit", "missing 'policy'")
    payload = checkpoint.load(trained_run)
    payload["config"] = "not toml = ="
    torch.save(payload, tmp_path / "noconfig.pt")
    one_line_error(mjrl_main("eval", "noconfig.pt"), "holds no readable config")


# --- bad input: run directories -----------------------------------------------------

def test_existing_run_dir_refused_unless_resume_or_overwrite(mjrl_main, tmp_path):
    assert mjrl_main("train", "pendulum-swingup", "--out", "run", *TINY)[0] == 0
    before = {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()}
    one_line_error(mjrl_main("train", "pendulum-swingup", "--out", "run", *TINY),
                   "run directory run already exists", "mjrl train --resume run",
                   "--overwrite", "another --out")
    one_line_error(mjrl_main("train", "--resume", "run", "--lr", "0.5"),
                   "cannot change lr when resuming run", "--iterations")
    one_line_error(mjrl_main("train", "--resume", "run", "--overwrite"), "contradict")
    one_line_error(mjrl_main("train", "--resume", "run", "--iterations", "1"),
                   "fewer than the 2 iterations", "--iterations 2 or more")
    one_line_error(mjrl_main("train", "--resume", "run", "--out", "other"), "drop --out")
    assert {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()} == before
    assert mjrl_main("train", "pendulum-swingup", "--out", "run", "--overwrite", *TINY)[0] == 0


def test_run_dir_not_writable(mjrl_main, tmp_path, monkeypatch):
    (tmp_path / "a-file").write_text("not a directory")
    one_line_error(mjrl_main("train", "pendulum-swingup", "--out", "a-file/run", *TINY),
                   "cannot write to run directory a-file/run", "choose another --out")
    one_line_error(mjrl_main("train", "pendulum-swingup", "--out", "a-file", *TINY),
                   "a-file exists and is not a directory")

    # A read-only directory (simulated: this test may run as root, which ignores modes).
    def read_only(self, *a, **k):
        raise PermissionError(errno.EACCES, "Permission denied", str(self))

    monkeypatch.setattr("pathlib.Path.write_text", read_only)
    one_line_error(mjrl_main("train", "pendulum-swingup", "--out", "ro", *TINY),
                   "cannot write to run directory ro (Permission denied)")


class _FullDisk:
    """A file object that writes ``budget`` bytes, then fails with ENOSPC."""

    def __init__(self, fh, budget: int):
        self.fh, self.budget = fh, budget

    def write(self, data):
        data = bytes(data) if not isinstance(data, str) else data
        if len(data) > self.budget:
            self.fh.write(data[: self.budget])
            self.budget = 0
            raise OSError(errno.ENOSPC, "No space left on device")
        self.budget -= len(data)
        return self.fh.write(data)

    def __getattr__(self, name):
        return getattr(self.fh, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.fh.close()


class FillDiskAfterFirstCheckpoint(Callback):
    """Once the first checkpoint exists, every checkpoint write runs out of space."""

    def __init__(self, monkeypatch):
        self.monkeypatch, self.first = monkeypatch, None

    def on_checkpoint(self, trainer, path):
        if self.first is None:
            self.first = (trainer.learner.iteration, path.read_bytes())
            self.monkeypatch.setattr(mjrl.atomic, "open",
                                     lambda p, mode: _FullDisk(open(p, mode), 1000),
                                     raising=False)


def test_disk_full_while_writing_checkpoint_keeps_previous(tmp_path, monkeypatch):
    hook = FillDiskAfterFirstCheckpoint(monkeypatch)
    with pytest.raises(CheckpointError) as info:
        train(tiny(iterations=4, checkpoint_every=2), tmp_path / "run", progress=False,
              callbacks=[hook])
    msg = str(info.value)
    assert "No space left on device" in msg and "previous checkpoint is intact" in msg
    assert f"mjrl train --resume {tmp_path / 'run'}" in msg
    path = tmp_path / "run" / "checkpoint.pt"
    assert path.read_bytes() == hook.first[1]  # untouched, not half-overwritten
    assert not list((tmp_path / "run").glob("*.tmp"))
    assert checkpoint.load(path)["iteration"] == hook.first[0] == 2
    monkeypatch.undo()
    result = resume(tmp_path / "run", progress=False)  # and the run can go on
    assert [m["iteration"] for m in result.metrics] == [1, 2, 3, 4]


class FillDiskOnMetrics(Callback):
    def on_checkpoint(self, trainer, path):
        trainer.log._fh = _FullDisk(trainer.log._fh, 10)


def test_disk_full_while_writing_metrics(tmp_path):
    with pytest.raises(RunDirError) as info:
        train(tiny(iterations=4, checkpoint_every=1), tmp_path / "run", progress=False,
              callbacks=[FillDiskOnMetrics()])
    msg = str(info.value)
    assert "metrics.jsonl: No space left on device" in msg
    assert "checkpoint in it is intact" in msg and "mjrl train --resume" in msg
    assert checkpoint.load(tmp_path / "run")["iteration"] == 1
    result = resume(tmp_path / "run", progress=False)
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["iteration"] for x in lines] == [1, 2, 3, 4]  # torn line dropped
    assert len(result.metrics) == 4


# --- faults during training ---------------------------------------------------------

def test_divergence_is_flagged_counted_and_training_goes_on(tmp_path, capsys, monkeypatch,
                                                           mujoco_own_log):
    monkeypatch.chdir(tmp_path)
    before = mujoco.MjLogConfig.get().logfile
    cfg = tiny(task=DivergingPendulum.name, iterations=3, batch_episodes=8)
    result = train(cfg, tmp_path / "run", progress=True)
    # MuJoCo's warnings about those episodes went to the run, not the working directory
    # (where only the plugin check of registry.make, before the run directory exists,
    # may have logged its one step of the task)
    assert (tmp_path / "run" / "mujoco.log").read_text().count("Nan, Inf or huge value") > 10
    cwd_log = tmp_path / "MUJOCO_LOG.TXT"
    assert not cwd_log.exists() or cwd_log.read_text().count("Nan, Inf") <= 1
    assert mujoco.MjLogConfig.get().logfile == before
    task = result.learner.task
    expected = [int((EpisodeSeeds(cfg.seed, i, 0, 8).initial_states(task).qvel > 1e11).sum())
                for i in range(3)]
    assert all(k >= 1 for k in expected) and sum(expected) < 24
    assert [m["diverged"] for m in result.metrics] == expected
    assert not any(m["skipped_update"] for m in result.metrics)
    assert all(math.isfinite(m["loss"]) and math.isfinite(m["cost_mean"])
               for m in result.metrics)
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["diverged"] for x in lines] == expected
    assert f"diverged {expected[-1]}" in capsys.readouterr().err  # the progress bar shows it
    assert all(torch.isfinite(p).all() for p in result.learner.policy.parameters())


def test_eval_reports_diverged_episodes_and_logs_mujoco_beside_the_run(tmp_path, capsys,
                                                                      monkeypatch,
                                                                      mujoco_own_log):
    monkeypatch.chdir(tmp_path)
    train(tiny(task=DivergingPendulum.name, iterations=1), tmp_path / "run")
    log, cwd_log = tmp_path / "run" / "mujoco.log", tmp_path / "MUJOCO_LOG.TXT"
    before = log.read_text().count("Nan, Inf or huge value")
    cwd_before = cwd_log.read_text().count("Nan, Inf") if cwd_log.exists() else 0
    capsys.readouterr()
    assert cli.main(["eval", str(tmp_path / "run"), "--episodes", "8"]) == 0
    out = capsys.readouterr().out.splitlines()
    # the evaluation's starts (seed 12345) have theta > 0 in some of the 8 episodes
    starts = DivergingPendulum().initial_batch(np.random.default_rng(12345), 8)
    k = int((starts.qvel > 1e11).sum())
    assert 0 < k < 8
    assert out[-1] == (f"{k} of 8 episodes diverged (the physics blew up; MuJoCo's "
                       f"warnings are in {log}): each counts its cost up to that step")
    assert log.read_text().count("Nan, Inf or huge value") > before
    # in the working directory at most the plugin check of loading the task, once
    assert (cwd_log.read_text().count("Nan, Inf") if cwd_log.exists() else 0) <= cwd_before + 1


def test_postfix_shows_divergence_and_skips():
    m = {"env_steps": 10, "cost_mean": 1.0, "diverged": 3, "skipped_update": True}
    assert "diverged 3" in _postfix([m]) and "update skipped" in _postfix([m])


def test_nan_observation_is_the_plugins_fault(mjrl_main, tmp_path):
    with pytest.raises(PluginError, match="test-nan-observation.*observe\\(\\) returned non-f"):
        train(tiny(task=NaNObservationPendulum.name), tmp_path / "api", progress=False)
    one_line_error(mjrl_main("train", NaNObservationPendulum.name, "--out", "run", *TINY),
                   "task 'test-nan-observation'", "observe() returned non-finite values")


def _poison_surrogate(monkeypatch, bad_calls, kind="loss"):
    """Make the policy-gradient surrogate non-finite on the given (1-based) calls."""
    real = mjrl.reinforce.surrogate
    calls = {"n": 0}

    def surrogate(policy, traj, adv):
        calls["n"] += 1
        loss = real(policy, traj, adv)
        if calls["n"] in bad_calls:
            p = policy.log_std_param.sum()
            if kind == "loss":
                return loss * float("nan")
            # finite value, infinite derivative: d sqrt(x)/dx at 0 (times 0) -> nan
            return loss + torch.sqrt(p * 0.0)
        return loss

    monkeypatch.setattr(mjrl.reinforce, "surrogate", surrogate)


@pytest.mark.parametrize("kind", ["loss", "gradient"])
def test_nonfinite_update_is_skipped_and_training_goes_on(tmp_path, monkeypatch, capsys, kind):
    _poison_surrogate(monkeypatch, {2}, kind)
    result = train(tiny(iterations=4), tmp_path / "run", progress=False)
    assert [m["skipped_update"] for m in result.metrics] == [False, True, False, False]
    assert "iteration 2: non-finite loss" in capsys.readouterr().err  # logged
    assert math.isfinite(result.metrics[1]["loss"]) == (kind == "gradient")
    # The skipped batch is discarded whole: the normalizer saw 3 batches, not 4.
    assert float(result.learner.normalizer.count) == 3 * 4 * 20
    assert all(torch.isfinite(p).all() for p in result.learner.policy.parameters())


def test_k_consecutive_skips_stop_with_last_good_checkpoint(mjrl_main, tmp_path, monkeypatch):
    _poison_surrogate(monkeypatch, set(range(4, 100)))
    cfg = tiny(iterations=10, checkpoint_every=1, max_skipped_updates=3)
    with pytest.raises(TrainingError) as info:
        train(cfg, tmp_path / "run", progress=False)
    msg = str(info.value)
    assert "3 consecutive updates had a non-finite loss or gradient" in msg
    assert "checkpoint.pt (iteration 3)" in msg and "--lr" in msg
    ckpt = checkpoint.load(tmp_path / "run")
    assert ckpt["iteration"] == 3
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["skipped_update"] for x in lines] == [False] * 3 + [True] * 3
    learner = load_learner(tmp_path / "run")  # the last good state, loadable
    assert all(torch.isfinite(p).all() for p in learner.policy.parameters())
    code, lines = mjrl_main("train", "pendulum-swingup", "--out", "cli", *TINY,
                            "--max-skipped-updates", "1")
    assert code == 2 and lines[0].startswith("mjrl: iteration 1: non-finite loss")
    assert len(lines) == 2 and lines[1].startswith("mjrl: error: 1 consecutive updates")
    assert "no checkpoint was written yet" in lines[1]


def test_errors_are_mjrl_errors():
    for exc in (UnknownTaskError, ConfigError, PluginError, CheckpointError, RunDirError,
                TrainingError):
        assert issubclass(exc, cli.MjrlError)
    with pytest.raises(UnknownTaskError):
        registry.make("no-such-task")


def test_smallest_valid_values_train(tmp_path):
    """The edges of every range work: one step, one episode, no hidden layer."""
    result = train(tiny(iterations=1, batch_episodes=1, horizon=1, hidden=[], baseline_hidden=[],
                        baseline_epochs=0, discount=0.0, eval_episodes=1), tmp_path / "run",
                   progress=False)
    assert len(result.metrics) == 1 and math.isfinite(result.eval_cost_mean)
