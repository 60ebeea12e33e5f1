"""A run's integrity: one writer per run, full disks, lost lines, runs that fail while
looking fine, plugins failing mid-run, foreign checkpoints, and the small things.

Each test drives what a user does (the ``mjrl`` command, in-process where one
process suffices, else a real subprocess) and asserts the one line the user sees
and that nothing checkpointed is lost. docs/reliability.md lists every case.
"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import torch

import mjrl.atomic
import mjrl.tasks.pendulum
from mjrl import checkpoint, cli, registry
from mjrl.config import TrainConfig, load_toml
from mjrl.errors import ConfigError, PluginError, RunDirError, TrainingError
from mjrl.learner import build, load_learner
from mjrl.rundir import LOCK, RunLock
from mjrl.tasks.pendulum import PendulumSwingup
from mjrl.train import Callback, resume, train
from mjrl.viz import readback

TINY = ["--batch-episodes", "4", "--horizon", "20", "--threads", "1", "--eval-episodes", "2",
        "--record-episodes", "0", "--no-progress"]
PENDULUM_XML = Path(mjrl.tasks.pendulum.__file__).with_name("pendulum.xml")


def tiny(**kw) -> TrainConfig:
    base = dict(task="pendulum-swingup", iterations=2, batch_episodes=4, horizon=20, threads=1,
                eval_episodes=2, record_episodes=0)
    return TrainConfig(**{**base, **kw})


@pytest.fixture
def mjrl_main(tmp_path, monkeypatch, capsys):
    """Run ``mjrl ARGS`` in-process in tmp_path; returns (status, stderr lines, stdout)."""
    monkeypatch.chdir(tmp_path)

    def run(*args):
        capsys.readouterr()
        try:
            code = cli.main([str(a) for a in args])
        except SystemExit as exc:  # argparse's own errors
            code = exc.code
        out = capsys.readouterr()
        return code, [line for line in out.err.splitlines() if line.strip()], out.out

    return run


def one_line_error(result, *needles) -> str:
    code, lines = result[:2]
    assert code == 2, (code, lines)
    assert len(lines) == 1, lines
    assert lines[0].startswith("mjrl: error: "), lines
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


# --- test tasks -----------------------------------------------------------------------

class FaultyPendulum(PendulumSwingup):
    """A pendulum plugin whose hook ``fault`` (set by a test) misbehaves only where
    `Task.validate` does not look: late in an episode, or for batches other than 2."""

    name = "test-faulty-pendulum"
    xml = str(PENDULUM_XML)
    fault = None

    def initial_state(self, rng, n):
        if self.fault == "initial_state":
            return np.zeros((2, 1)), np.zeros((2, 1))  # right for n = 2 only
        return super().initial_state(rng, n)

    def observe(self, state):
        if self.fault == "observe" and state.step >= 50:
            raise RuntimeError("sensor lost")
        return super().observe(state)

    def cost(self, state, action):
        cost = super().cost(state, action)
        return cost + 1e300 if self.fault == "cost" else cost

    def terminal(self, state):
        return np.zeros(2, dtype=bool) if self.fault == "terminal" else None

    def applied_control(self, action):
        return action[:2] if self.fault == "applied_control" else action


class GearedPendulum(PendulumSwingup):
    """A plugin whose motor has gear 1e12: every episode diverges in its first step."""

    name = "test-geared-pendulum"
    xml = PENDULUM_XML.read_text().replace('gear="2"', 'gear="1e12"')


@pytest.fixture(autouse=True)
def _test_tasks():
    for cls in (FaultyPendulum, GearedPendulum):
        registry.register(cls, source="test")


_STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_orphans():
    yield
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)


def mjrl_process(cwd: Path, *args, name="proc") -> subprocess.Popen:
    """The real ``mjrl`` command in a subprocess; its output goes to files."""
    out, err = open(cwd / f"{name}.out", "w"), open(cwd / f"{name}.err", "w")
    proc = subprocess.Popen([sys.executable, "-m", "mjrl.cli", *map(str, args)], cwd=cwd,
                            stdout=out, stderr=err, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    proc.stderr_path = cwd / f"{name}.err"
    _STARTED.append(proc)
    return proc


def wait_until(predicate, proc, timeout=300.0, what=""):
    deadline = time.monotonic() + timeout
    while not predicate():
        if proc.poll() is not None:
            raise AssertionError(f"process ended ({proc.returncode}) before {what}: "
                                 + proc.stderr_path.read_text()[-2000:])
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def checkpoint_iteration(run: Path) -> int | None:
    try:
        return int(torch.load(run / "checkpoint.pt", weights_only=True)["iteration"])
    except Exception:
        return None


def metrics_iterations(run: Path) -> list[int]:
    return [json.loads(x)["iteration"] for x in (run / "metrics.jsonl").read_text().splitlines()]


@contextmanager
def tmpfs(path: Path, size: str, *options: str):
    """A real, small file system at ``path`` (root and mount needed, else the test skips)."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    opts = ",".join([f"size={size}", *options])
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {proc.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


# --- 1. one process per run directory ---------------------------------------------------

def test_a_run_in_use_is_refused_at_once_and_a_dead_holder_does_not_block(mjrl_main, tmp_path):
    run = tmp_path / "run"
    proc = mjrl_process(tmp_path, "train", "pendulum-swingup", "--out", "run",
                        "--iterations", 100_000, "--checkpoint-every", 1, *TINY)
    wait_until(lambda: checkpoint_iteration(run) is not None, proc, what="a checkpoint")
    holder = f"run directory run is in use by process {proc.pid} (mjrl train pendulum-swingup"
    for args in (("train", "--resume", "run", "--iterations", 100_001),
                 ("train", "pendulum-swingup", "--out", "run", "--overwrite", *TINY)):
        t0 = time.monotonic()
        one_line_error(mjrl_main(*args), holder, "one process at a time may write a run")
        assert time.monotonic() - t0 < 20  # at once: no iteration was run
    assert proc.poll() is None  # the holder goes on, untouched
    # Reading a run that is being written works: the checkpoint is always whole, the
    # metrics are read up to the checkpoint's iteration.
    code, lines, out = mjrl_main("eval", "run", "--episodes", 2)
    assert code == 0 and "deterministic policy" in out, lines
    code, lines, out = mjrl_main("record", "run", "--episodes", 1, "--out", "now.rrd")
    assert code == 0 and readback.verify(tmp_path / "now.rrd").returncode == 0, lines
    os.kill(proc.pid, signal.SIGKILL)  # the kernel releases a dead holder's lock
    proc.wait(30)
    done = checkpoint_iteration(run)
    code, lines, _ = mjrl_main("train", "--resume", "run", "--iterations", done + 1,
                               "--no-progress")
    assert code == 0, lines
    assert metrics_iterations(run) == list(range(1, done + 2))


def test_run_lock_is_exclusive_and_released(tmp_path):
    with RunLock(tmp_path):
        with pytest.raises(RunDirError, match=f"is in use by process {os.getpid()} "):
            RunLock(tmp_path).acquire()
        with pytest.raises(RunDirError, match="is in use by process"):
            train(tiny(), tmp_path, overwrite=True, progress=False)
    RunLock(tmp_path).acquire().release()  # free again
    assert (tmp_path / LOCK).exists()


def test_temporary_files_are_per_process_and_stale_ones_go(tmp_path):
    target = tmp_path / "checkpoint.pt"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".checkpoint.pt.{dead.pid}.tmp"
    older = tmp_path / f".checkpoint.pt.{dead.pid}.0.tmp"  # the recorder's former name
    live = tmp_path / f".checkpoint.pt.{os.getppid()}.tmp"  # a process that is running
    for f in (stale, older, live):
        f.write_bytes(b"half")
    assert mjrl.atomic.temporary(target).name == f".checkpoint.pt.{os.getpid()}.tmp"
    mjrl.atomic.write_bytes(target, b"whole")
    assert target.read_bytes() == b"whole"
    assert not stale.exists() and not older.exists() and live.exists()


# --- 2. a full disk ---------------------------------------------------------------------

@pytest.mark.parametrize("size,fails", [
    ("4k", "could not write R/config.toml: No space left on device"),
    ("160k", "could not write checkpoint R/checkpoint.pt: No space left on device; the "
             "previous checkpoint is intact"),
    ("400k", "could not write R/episodes.rrd: No space left on device; the checkpoint in it "
             "is intact"),
])
def test_full_disk_is_one_line_and_keeps_every_file_whole(mjrl_main, tmp_path, monkeypatch,
                                                          size, fails):
    """A real tmpfs of ``size``: 4k fills at config.toml, 160k at the second checkpoint,
    400k at the recording of the final policy (the default)."""
    with tmpfs(tmp_path / "disk", size):
        monkeypatch.chdir(tmp_path / "disk")
        code, lines, _ = mjrl_main("train", "pendulum-swingup", "--out", "R", "--iterations", 4,
                                   "--checkpoint-every", 2, "--batch-episodes", 4,
                                   "--threads", 1, "--no-progress")
        assert code == 2 and len(lines) == 1 and lines[0].startswith("mjrl: error: "), lines
        assert fails in lines[0]
        run = tmp_path / "disk" / "R"
        assert not list(run.glob("*.tmp"))
        if (run / "config.toml").exists():  # whole, or not there
            assert load_toml(run / "config.toml").task == "pendulum-swingup"
        if (run / "checkpoint.pt").exists():
            assert load_learner(run).iteration in (2, 4)
        assert not (run / "episodes.rrd").exists()
        monkeypatch.chdir(tmp_path)  # out of the file system before it goes


class FullDiskFor:
    """`mjrl.atomic`'s open for one file name: it takes ``budget`` bytes, then ENOSPC."""

    def __init__(self, name: str, budget: int = 100):
        self.name, self.budget = name, budget

    def __call__(self, path, mode):
        fh = open(path, mode)
        if not Path(path).name.startswith(f".{self.name}."):
            return fh
        budget = self.budget

        class Full:
            def write(self, data):
                fh.write(bytes(data)[:budget])
                raise OSError(errno.ENOSPC, "No space left on device")

            def __getattr__(self, attr):
                return getattr(fh, attr)

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                fh.close()

        return Full()


def test_recording_on_a_full_disk_is_the_run_dir_error(tmp_path, monkeypatch):
    monkeypatch.setattr(mjrl.atomic, "open", FullDiskFor("episodes.rrd"), raising=False)
    with pytest.raises(RunDirError) as info:
        train(tiny(record_episodes=1), tmp_path / "run", progress=False)
    assert str(info.value) == (
        f"could not write {tmp_path / 'run' / 'episodes.rrd'}: No space left on device; the "
        f"checkpoint in it is intact: free disk space or fix the directory, then continue "
        f"with `mjrl train --resume {tmp_path / 'run'}`")
    assert checkpoint_iteration(tmp_path / "run") == 2
    assert not list((tmp_path / "run").glob("*.tmp"))


def test_exit_path_never_replaces_the_error_being_raised(tmp_path, monkeypatch):
    """The checkpoint hits the full disk first; the recorder's flush on the way out
    fails too, and the user still sees the checkpoint's error."""
    full_checkpoint, full_recording = FullDiskFor("checkpoint.pt"), FullDiskFor("episodes.rrd")

    class FillAfterFirstIteration(Callback):
        def on_iteration(self, trainer, metrics):
            monkeypatch.setattr(mjrl.atomic, "open",
                                lambda p, mode: full_recording(p, mode)
                                if ".episodes.rrd." in str(p) else full_checkpoint(p, mode),
                                raising=False)

    with pytest.raises(checkpoint.CheckpointError, match="could not write checkpoint"):
        train(tiny(record_episodes=1, checkpoint_every=1), tmp_path / "run", progress=False,
              callbacks=[FillAfterFirstIteration()])


def test_config_toml_is_written_atomically(tmp_path, monkeypatch):
    monkeypatch.setattr(mjrl.atomic, "open", FullDiskFor("config.toml", 50), raising=False)
    with pytest.raises(RunDirError, match="could not write .*config.toml: No space left"):
        train(tiny(), tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / "config.toml").exists()  # no half file
    assert not list((tmp_path / "run").glob("*.tmp"))


# --- 3. metrics.jsonl on resume -----------------------------------------------------------

def test_metrics_are_flushed_to_disk_before_each_checkpoint(tmp_path, monkeypatch):
    synced = []
    real = os.fsync

    def fsync(fd):
        synced.append(Path(os.readlink(f"/proc/self/fd/{fd}")).name)
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    train(tiny(iterations=3, checkpoint_every=1), tmp_path / "run", progress=False)
    order = [n for n in synced if n in ("metrics.jsonl", f".checkpoint.pt.{os.getpid()}.tmp")]
    assert order == ["metrics.jsonl", f".checkpoint.pt.{os.getpid()}.tmp"] * 4  # 3 + final


def test_resume_keeps_good_lines_after_a_bad_one_and_warns_of_lost_ones(tmp_path, capsys):
    run = tmp_path / "run"
    train(tiny(iterations=4, checkpoint_every=2), run, progress=False)
    lines = (run / "metrics.jsonl").read_text().splitlines()
    # the repro: a file cut to its first two lines
    (run / "metrics.jsonl").write_text("\n".join(lines[:2]) + "\n")
    capsys.readouterr()
    resume(run, {"iterations": 6}, progress=False)
    assert capsys.readouterr().err.splitlines()[0] == (
        f"mjrl: warning: {run / 'metrics.jsonl'} holds 2 intact lines of the 4 its checkpoint "
        "counted (missing: iterations 3, 4); the run continues without them")
    assert metrics_iterations(run) == [1, 2, 5, 6]
    # one damaged line in the middle: the good lines after it stay
    train(tiny(iterations=4, checkpoint_every=2), run, overwrite=True, progress=False)
    lines = (run / "metrics.jsonl").read_text().splitlines()
    lines[1] = '{"iteration": 2, "cost_mean": 1.0, "tor'
    (run / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    resume(run, {"iterations": 5}, progress=False)
    assert "(missing: iteration 2; 1 unreadable line dropped)" in capsys.readouterr().err
    assert metrics_iterations(run) == [1, 3, 4, 5]
    # the next resume finds every line its checkpoint counted: no warning
    resume(run, {"iterations": 6}, progress=False)
    assert "warning" not in capsys.readouterr().err
    assert metrics_iterations(run) == [1, 3, 4, 5, 6]


# --- 4. runs that fail while looking fine -------------------------------------------------

def test_absurd_task_options_are_refused(mjrl_main):
    one_line_error(mjrl_main("train", "pendulum-swingup", "--iterations", 2, *TINY,
                             "--task-option", "process_noise=1e300"),
                   "task option process_noise = 1e+300 is invalid: it must lie in [0, 1e+06]")
    one_line_error(mjrl_main("train", "pendulum-swingup", "--iterations", 2, *TINY,
                             "--task-option", "obs_noise=inf"),
                   "task option obs_noise = inf is invalid")


def test_a_batch_without_a_finite_step_is_a_skipped_update(mjrl_main, tmp_path):
    code, lines, out = mjrl_main("train", GearedPendulum.name, "--out", "run", "--iterations", 2,
                                 *TINY)
    assert code == 0
    assert lines == [f"mjrl: iteration {i}: no finite env step (every episode diverged at "
                     f"its first step); update skipped ({i} in a row, limit 5)" for i in (1, 2)]
    assert "diverged episodes: 8 of 8; skipped updates: 2 of 2 iterations" in out
    rows = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["skip_reason"] for r in rows] == ["no_env_step"] * 2
    # the checkpoint holds the untouched initial policy
    initial = build(load_learner(tmp_path / "run").config).policy.state_dict()
    for k, v in load_learner(tmp_path / "run").policy.state_dict().items():
        assert torch.equal(v, initial[k]), k
    code, lines, _ = mjrl_main("train", GearedPendulum.name, "--out", "stop", "--iterations", 9,
                               "--max-skipped-updates", 2, *TINY)
    assert code == 2 and lines[-1] == (
        "mjrl: error: 2 consecutive iterations had no finite env step (every episode diverged "
        "at its first step); stopping: no checkpoint was written yet. The physics diverges at "
        "once: check the task's --task-option values and its model (actuator gears, masses, "
        "time step), in a new run")


def test_an_update_to_non_finite_parameters_is_skipped_and_undone(mjrl_main, tmp_path):
    code, lines, out = mjrl_main("train", "point-mass-reach", "--out", "run", "--iterations", 3,
                                 "--checkpoint-every", 1, "--lr", "1e308", *TINY)
    assert code == 0, lines
    assert lines[0].startswith("mjrl: iteration 1: the update made the parameters non-finite")
    assert lines[0].endswith("they are restored; update skipped (1 in a row, limit 5)")
    assert "skipped updates: 3 of 3 iterations" in out
    payload = checkpoint.load(tmp_path / "run")
    assert all(torch.isfinite(v).all() for v in payload["policy"].values())
    assert payload["optimizer"]["state"] == {}  # Adam's moments were put back too
    initial = build(load_learner(tmp_path / "run").config).policy.state_dict()
    assert all(torch.equal(v, initial[k]) for k, v in payload["policy"].items())


def test_a_non_finite_learner_is_never_checkpointed(tmp_path):
    class PoisonBaseline(Callback):
        def on_iteration(self, trainer, metrics):
            if metrics["iteration"] == 2:
                with torch.no_grad():
                    next(trainer.learner.baseline.parameters()).fill_(float("nan"))

    with pytest.raises(TrainingError) as info:
        train(tiny(iterations=4, checkpoint_every=1), tmp_path / "run", progress=False,
              callbacks=[PoisonBaseline()])
    assert str(info.value).startswith(
        "iteration 2: the baseline parameters became non-finite; stopping without "
        f"checkpointing it: the last good checkpoint is {tmp_path / 'run' / 'checkpoint.pt'} "
        "(iteration 1)")
    assert checkpoint_iteration(tmp_path / "run") == 1


# --- 5. a plugin failing during training --------------------------------------------------

@pytest.mark.parametrize("fault,message", [
    ("observe", "task 'test-faulty-pendulum': observe() raised RuntimeError: sensor lost "
                "(at control step 50)"),
    ("initial_state", "task 'test-faulty-pendulum': initial_state() returned qpos of shape "
                      "(2, 1), expected (1, 1)"),
    ("terminal", "task 'test-faulty-pendulum': terminal() returned shape (2,), expected (4,) "
                 "or None (at control step 0)"),
    ("applied_control", "task 'test-faulty-pendulum': applied_control() returned shape "
                        "(2, 1), expected (4, 1)"),
    ("cost", "task 'test-faulty-pendulum': cost() returned values beyond float32's range "
             "(1e+300 at control step 0)"),
])
def test_a_plugin_failing_mid_run_is_its_fault_and_the_checkpoint_stays(
        mjrl_main, tmp_path, monkeypatch, fault, message):
    args = ["--horizon", 60, "--batch-episodes", 4, "--threads", 1, "--eval-episodes", 1,
            "--record-episodes", 0, "--no-progress"]
    assert mjrl_main("train", FaultyPendulum.name, "--out", "run", "--iterations", 2,
                     "--checkpoint-every", 1, *args)[0] == 0
    before = (tmp_path / "run" / "checkpoint.pt").read_bytes()
    monkeypatch.setattr(FaultyPendulum, "fault", fault)
    line = one_line_error(mjrl_main("train", "--resume", "run", "--iterations", 4,
                                    "--no-progress"))
    assert line == f"mjrl: error: {message}"
    assert (tmp_path / "run" / "checkpoint.pt").read_bytes() == before
    monkeypatch.setattr(FaultyPendulum, "fault", None)
    assert mjrl_main("train", "--resume", "run", "--iterations", 4, "--no-progress")[0] == 0


def test_a_plugin_failing_mid_run_in_lanes_is_its_fault(tmp_path, monkeypatch):
    monkeypatch.setattr(FaultyPendulum, "fault", "observe")
    with pytest.raises(PluginError, match=r"observe\(\) raised RuntimeError: sensor lost "
                                          r"\(at control step 50\)"):
        train(tiny(task=FaultyPendulum.name, horizon=60, batch_episodes=64, threads=2),
              tmp_path / "run", progress=False)


# --- 6. a foreign checkpoint, an edited config.toml -----------------------------------------

def test_resume_refuses_a_checkpoint_that_is_not_the_runs(mjrl_main, tmp_path):
    assert mjrl_main("train", "pendulum-swingup", "--out", "a", "--iterations", 2, *TINY)[0] == 0
    assert mjrl_main("train", "cartpole-swingup", "--out", "b", "--iterations", 2, *TINY)[0] == 0
    metrics = (tmp_path / "a" / "metrics.jsonl").read_text()
    shutil.copy(tmp_path / "b" / "checkpoint.pt", tmp_path / "a" / "checkpoint.pt")
    one_line_error(mjrl_main("train", "--resume", "a", "--iterations", 3),
                   "a/config.toml does not match a/checkpoint.pt (task = 'pendulum-swingup' "
                   "in config.toml, 'cartpole-swingup' in checkpoint.pt",
                   "config.toml was edited, or the checkpoint comes from another run",
                   "restore config.toml (or delete it to take the checkpoint's config)",
                   "--config a/config.toml")
    assert (tmp_path / "a" / "metrics.jsonl").read_text() == metrics  # nothing mixed in
    # an edited config.toml (another lr) is refused, not overwritten
    config = (tmp_path / "b" / "config.toml").read_text()
    edited = config.replace("\nlr = 0.003\n", "\nlr = 0.05\n")
    assert edited != config
    (tmp_path / "b" / "config.toml").write_text(edited)
    one_line_error(mjrl_main("train", "--resume", "b", "--iterations", 3),
                   "lr = 0.05 in config.toml, 0.003 in checkpoint.pt")
    assert (tmp_path / "b" / "config.toml").read_text() == edited
    (tmp_path / "b" / "config.toml").unlink()  # the way out the message names
    assert mjrl_main("train", "--resume", "b", "--iterations", 3, "--no-progress")[0] == 0
    assert "lr = 0.003" in (tmp_path / "b" / "config.toml").read_text()


# --- 7. config files ------------------------------------------------------------------

def test_keys_outside_the_train_table_are_refused(mjrl_main, tmp_path):
    (tmp_path / "c.toml").write_text("lr = 0.05\n[train]\niterations = 2\n")
    one_line_error(mjrl_main("train", "--config", "c.toml"),
                   "config file c.toml: key 'lr' is outside the [train] table, where every "
                   "option goes; move it under [train] (or remove it)")
    (tmp_path / "t.toml").write_text("[train]\niterations = 2\n[policy]\nhidden = [8]\n")
    one_line_error(mjrl_main("train", "--config", "t.toml"), "table [policy] is outside")
    (tmp_path / "flat.toml").write_text("iterations = 2\nlr = 0.05\n")  # flat files still work
    assert load_toml(tmp_path / "flat.toml").lr == 0.05
    with pytest.raises(ConfigError, match="unknown config key 'other'"):
        load_toml(_write(tmp_path / "o.toml", "iterations = 2\n[other]\nx = 1\n"))


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# --- 8. eval and record arguments ---------------------------------------------------------

@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("trained") / "run"
    train(tiny(), run, progress=False)
    return run


def test_eval_and_record_check_seed_and_out(mjrl_main, tmp_path, trained_run, monkeypatch):
    for command in (("eval", trained_run), ("record", trained_run)):
        one_line_error(mjrl_main(*command, "--seed", -1),
                       "--seed -1 is invalid: it must be an integer in [0, 2**64)")
        one_line_error(mjrl_main(*command, "--seed", 2**64), "--seed 18446744073709551616")
    (tmp_path / "adir").mkdir()
    one_line_error(mjrl_main("record", trained_run, "--out", "adir"),
                   "--out adir is a directory; give a file name, like adir/episodes.rrd")
    (tmp_path / "a-file").write_text("")
    one_line_error(mjrl_main("record", trained_run, "--out", "a-file/x.rrd"),
                   "--out a-file/x.rrd cannot be written (a-file is a file, not a directory); "
                   "choose another --out")
    assert mjrl_main("record", trained_run, "--out", "new/dir/x.rrd")[0] == 0  # made for it
    assert readback.verify(tmp_path / "new" / "dir" / "x.rrd").returncode == 0


def test_record_into_a_read_only_directory(mjrl_main, tmp_path, trained_run):
    with tmpfs(tmp_path / "ro", "64k", "ro"):
        one_line_error(mjrl_main("record", trained_run, "--out", "ro/x.rrd"),
                       "--out ro/x.rrd cannot be written (Read-only file system); choose "
                       "another --out")


def test_record_on_a_full_disk_is_one_line(mjrl_main, tmp_path, trained_run, monkeypatch):
    monkeypatch.setattr(mjrl.atomic, "open", FullDiskFor("x.rrd"), raising=False)
    one_line_error(mjrl_main("record", trained_run, "--out", "x.rrd"),
                   "could not write x.rrd: No space left on device; free disk space or choose "
                   "another --out")
    assert not list(tmp_path.glob(".x.rrd.*"))


# --- 9. the small things ------------------------------------------------------------------

def test_killed_recorders_leftovers_are_removed(tmp_path):
    run = tmp_path / "run"
    train(tiny(record_episodes=1), run, progress=False)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    leftover = run / f".episodes.rrd.{dead.pid}.0.tmp"  # what SIGKILL mid-write leaves
    leftover.write_bytes(b"half a recording")
    resume(run, {"iterations": 3}, progress=False)  # the next write removes it
    assert not leftover.exists()
    leftover.write_bytes(b"half a recording")
    train(tiny(), run, overwrite=True, progress=False)  # and so does --overwrite
    assert not leftover.exists()


def test_sigint_during_the_final_recording_exits_130(tmp_path):
    run = tmp_path / "run"
    proc = mjrl_process(tmp_path, "train", "pendulum-swingup", "--out", "run", "--iterations", 2,
                        "--batch-episodes", 2, "--horizon", 20, "--threads", 1,
                        "--checkpoint-every", 1000, "--eval-episodes", 200,
                        "--record-episodes", 60, "--no-progress")
    # the only checkpoint is the final one: once it exists, the run is finishing
    wait_until(lambda: checkpoint_iteration(run) == 2, proc, what="the final checkpoint")
    proc.send_signal(signal.SIGINT)
    code = proc.wait(300)
    err = proc.stderr_path.read_text()
    assert code == 130, err
    assert ("mjrl: interrupted by SIGINT: checkpoint run/checkpoint.pt written at iteration 2. "
            "Continue with: mjrl train --resume run") in err
    assert "Traceback" not in err
    assert checkpoint_iteration(run) == 2


def test_sigint_while_importing_is_one_line(tmp_path):
    """Ctrl-C while torch is still importing (made certain by an import hook that sends
    the signal when torch is first asked for)."""
    program = (
        "import os, runpy, signal, sys\n"
        "sys.argv = ['mjrl', 'tasks']\n"
        "class Interrupt:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch':\n"
        "            os.kill(os.getpid(), signal.SIGINT)\n"
        "sys.meta_path.insert(0, Interrupt())\n"
        "runpy.run_module('mjrl.cli', run_name='__main__')\n")
    proc = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr == "mjrl: interrupted\n"


def test_a_plain_pickle_is_refused_without_a_torch_warning(mjrl_main, tmp_path):
    import pickle

    (tmp_path / "plain.pt").write_bytes(pickle.dumps({"weights": [1.0, 2.0]}, protocol=4))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        one_line_error(mjrl_main("eval", "plain.pt"), "plain.pt is unreadable")
    assert not caught, [str(w.message) for w in caught]


def test_edge_configs_print_no_torch_warning(mjrl_main):
    """The smallest valid values (one step, one episode, no hidden layer) used to make
    torch warn about the variance of a single value."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, lines, _ = mjrl_main("train", "pendulum-swingup", "--out", "edge",
                                   "--iterations", 1, "--batch-episodes", 1, "--horizon", 1,
                                   "--hidden", "", "--baseline-hidden", "",
                                   "--baseline-epochs", 0, "--discount", 0, "--eval-episodes",
                                   1, "--record-episodes", 0, "--threads", 1, "--no-progress")
    assert code == 0, lines
    assert not caught, [str(w.message) for w in caught]


def test_a_task_file_that_exits_is_a_plugin_error(mjrl_main, tmp_path):
    (tmp_path / "quits.py").write_text("import sys\nsys.exit(3)\n")
    one_line_error(mjrl_main("train", "--task-file", "quits.py", *TINY),
                   f"task file {tmp_path / 'quits.py'} failed to import: SystemExit: 3")
