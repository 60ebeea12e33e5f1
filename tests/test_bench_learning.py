"""bench/learning.py runs end to end at a tiny budget and writes its table and curves."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import learning  # noqa: E402


def test_learning_bench_writes_table_curves_and_json(tmp_path, capsys):
    out = tmp_path / "results"
    argv = ["--tasks", "pendulum-swingup,dmc-pendulum-swingup", "--env-steps", "160,320",
            "--seeds", "0,1", "--out", str(out), "--runs-dir", str(tmp_path / "runs"),
            "--eval-episodes", "2", "--curve-points", "2", "--threads", "1",
            "--set", "batch_episodes=4", "--set", "horizon=20", "--set", "record_every=0"]
    runs = learning.main(argv)
    assert set(runs) == {"pendulum-swingup", "dmc-pendulum-swingup"}
    # 4 x 20 = 80 steps per iteration, budgets 160 and 320; curve points every half budget
    assert [len(r["curve"]) for r in runs["pendulum-swingup"]] == [3, 3]
    assert [p["env_steps"] for p in runs["pendulum-swingup"][0]["curve"]] == [0, 80, 160]
    assert runs["dmc-pendulum-swingup"][0]["curve"][-1]["env_steps"] == 320
    assert runs["dmc-pendulum-swingup"][0]["curve"][-1]["score_mean"] is not None
    assert runs["pendulum-swingup"][0]["curve"][-1]["score_mean"] is None
    # seeds differ, a seed's initial point is its run's own initial policy
    c0, c1 = (r["curve"][0]["cost_mean"] for r in runs["pendulum-swingup"])
    assert c0 != c1
    text = (out / "learning.md").read_text()
    assert "python bench/learning.py --tasks pendulum-swingup,dmc-pendulum-swingup" in text
    mirrors, costs = (section.split("\n\n")[1].splitlines()[2:]
                      for section in text.split("## ")[1:3])
    assert [r.split("|")[1].strip() for r in mirrors] == ["dmc-pendulum-swingup"]
    assert [r.split("|")[1].strip() for r in costs] == ["pendulum-swingup"]
    assert learning.ANCHORS["dmc-pendulum-swingup"] in mirrors[0]
    # score IQM [95% CI] and the worst seed come from the seeds' final scores
    final = [r["curve"][-1]["score_mean"] for r in runs["dmc-pendulum-swingup"]]
    cells = [c.strip() for c in mirrors[0].split("|")]
    assert cells[4].startswith(learning._num(sum(final) / 2) + " [")  # two seeds: the mean
    assert cells[5] == learning._num(min(final))
    for name in [*runs, "aggregate"]:
        png = out / f"learning-{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    saved = json.loads((out / "learning.json").read_text())
    assert saved["runs"]["pendulum-swingup"][1]["seed"] == 1
    # the saved run config records the tuned defaults overridden by --set
    cfg = saved["runs"]["pendulum-swingup"][0]["config"]
    # the budget is a step budget: iterations only bound it (>= 1 step per episode)
    assert cfg["batch_episodes"] == 4 and cfg["max_env_steps"] == 160
    assert cfg["iterations"] == 40


def _two_tiny_seeds(out: Path, runs: Path) -> list[str]:
    """Two seeds of point-mass-reach, two iterations of 4 x 20 steps each."""
    return ["--tasks", "point-mass-reach", "--env-steps", "160", "--seeds", "0,1",
            "--out", str(out), "--runs-dir", str(runs), "--eval-episodes", "2",
            "--curve-points", "2", "--threads", "1", "--set", "batch_episodes=4",
            "--set", "horizon=20", "--set", "record_every=0"]


def _record_training(monkeypatch, key) -> list:
    """The runs `learning.main` trains from here on, as ``key(task, seed)``, in order."""
    trained = []
    real = learning.run_one

    def run_one(task, steps, seed, *a, **k):
        trained.append(key(task, seed))
        return real(task, steps, seed, *a, **k)

    monkeypatch.setattr(learning, "run_one", run_one)
    return trained


def test_resume_reuses_finished_runs_of_the_same_command(tmp_path, monkeypatch):
    """An interrupted invocation, continued with --resume, trains only the missing runs,
    and ends with the table an uninterrupted one writes."""
    out = tmp_path / "results"
    argv = _two_tiny_seeds(out, tmp_path / "runs")
    full = learning.main(argv)
    saved = json.loads((out / "learning.json").read_text())
    # as if interrupted during seed 1: only seed 0 was saved
    saved["runs"]["point-mass-reach"] = saved["runs"]["point-mass-reach"][:1]
    (out / "learning.json").write_text(json.dumps(saved))
    trained = _record_training(monkeypatch, lambda task, seed: seed)
    again = learning.main([*argv, "--resume"])
    assert trained == [1]
    assert [r["curve"] for r in again["point-mass-reach"]] == \
        [r["curve"] for r in full["point-mass-reach"]]
    text = (out / "learning.md").read_text()
    assert "1 of 2 runs were carried over" in text
    assert "--resume" not in text.split("Reproduce with")[1].split("\n")[0]
    # a run saved before a config option existed matches that option at its default
    saved = json.loads((out / "learning.json").read_text())
    for r in saved["runs"]["point-mass-reach"]:
        assert r["config"].pop("log_std_lr") == 0.0
    (out / "learning.json").write_text(json.dumps(saved))
    trained.clear()
    learning.main([*argv, "--resume"])
    assert trained == []
    learning.main([*argv, "--set", "log_std_lr=0.01", "--resume"])
    assert trained == [0, 1]
    # a different command (here another --set) reuses nothing
    trained.clear()
    learning.main([*argv, "--set", "lr=0.01", "--resume"])
    assert trained == [0, 1]


def test_resume_retrains_runs_made_with_other_library_versions(tmp_path, monkeypatch, capsys):
    """A seed trains bit for bit the same only with the same CPU and MuJoCo, torch and
    numpy: a run saved with others (or with none recorded) is trained again."""
    out = tmp_path / "results"
    argv = _two_tiny_seeds(out, tmp_path / "runs")
    learning.main(argv)
    here = learning.software()
    assert set(here) == {"cpu", "mujoco", "torch", "numpy"}
    text = (out / "learning.md").read_text()
    assert f"Made with mujoco {here['mujoco']}, torch {here['torch']}, numpy " in text
    saved = json.loads((out / "learning.json").read_text())
    assert [r["software"] for r in saved["runs"]["point-mass-reach"]] == [here, here]
    saved["runs"]["point-mass-reach"][0]["software"]["mujoco"] = "0.0.1"
    del saved["runs"]["point-mass-reach"][1]["software"]
    (out / "learning.json").write_text(json.dumps(saved))
    trained = _record_training(monkeypatch, lambda task, seed: seed)
    capsys.readouterr()
    learning.main([*argv, "--resume"])
    assert trained == [0, 1]
    said = capsys.readouterr().out
    assert "point-mass-reach seed 0: retrained, saved with mujoco 0.0.1" in said
    assert "point-mass-reach seed 1: retrained, saved with no versions recorded" in said


def test_resume_after_a_changed_command_retrains_only_the_changed_runs(tmp_path,
                                                                       monkeypatch):
    """A new budget for one task retrains that task only; another --curve-points, whose
    evaluation marks are not in the config, retrains everything."""
    out, runs = tmp_path / "results", tmp_path / "runs"
    argv = _two_tiny_seeds(out, runs)
    learning.main(argv)
    trained = _record_training(monkeypatch, lambda task, seed: (task, seed))
    two = [*argv, "--tasks", "point-mass-reach,reacher", "--env-steps", "160,80"]
    learning.main([*two, "--resume"])
    assert trained == [("reacher", 0), ("reacher", 1)]  # point-mass-reach carried over
    text = (out / "learning.md").read_text()
    assert "2 of 4 runs were carried over" in text
    trained.clear()
    learning.main([*two[:-2], "--env-steps", "160,160", "--resume"])
    assert trained == [("reacher", 0), ("reacher", 1)]  # reacher's budget changed
    trained.clear()
    learning.main([*two, "--curve-points", "3", "--resume"])
    assert len(trained) == 4


def test_interrupt_is_one_line_and_keeps_finished_runs(tmp_path, monkeypatch, capsys):
    out = tmp_path / "results"
    argv = _two_tiny_seeds(out, tmp_path / "runs")
    real = learning.run_one

    def ctrl_c_on_seed_1(task, steps, seed, *a, **k):
        if seed == 1:
            raise KeyboardInterrupt
        return real(task, steps, seed, *a, **k)

    monkeypatch.setattr(learning, "run_one", ctrl_c_on_seed_1)
    with pytest.raises(SystemExit) as stop:
        learning._main(argv)
    assert stop.value.code == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("learning: interrupted by SIGINT") and "--resume" in err[-1]
    saved = json.loads((out / "learning.json").read_text())
    assert [r["seed"] for r in saved["runs"]["point-mass-reach"]] == [0]


@pytest.mark.parametrize("extra, says", [
    (["--tasks", "pendulum-swingup,nosuch"], "learning: error: unknown task 'nosuch'"),
    (["--set", "foo=1"], "learning: error: --set: unknown config key 'foo'"),
    (["--set", "batch_episodes=0"], "batch_episodes = 0 is invalid"),
    # half-cheetah's tuned optimizer is npg, whose step lr does not set
    (["--tasks", "point-mass-reach,half-cheetah", "--set", "lr=0.01"],
     "--set lr has no effect on half-cheetah, whose optimizer is npg (from "
     "tasks/half-cheetah.toml)"),
    # --plain-reinforce refuses GAE(0.95) (point-mass-reach's tuned defaults) and npg
    (["--plain-reinforce"], "--plain-reinforce: point-mass-reach would train with policy "
     "gradient with GAE(0.95)"),
    (["--plain-reinforce", "--set", "gae_lambda=1", "--set", "optimizer=npg"],
     "would train with natural-gradient REINFORCE"),
    (["--defaults", "nowhere"], "--defaults nowhere: there is no nowhere/point-mass-reach.toml"),
    (["--seeds", "x"], "learning: --seeds 'x' is invalid"),
    (["--jobs", "0"], "learning: --jobs 0 is invalid: give 1 or more"),
    (["--seeds", "3-x"], "learning: --seeds '3-x' is invalid"),
])
def test_bad_input_is_one_line_and_status_2_before_any_run(extra, says, tmp_path, monkeypatch,
                                                         capsys):
    trained = []
    monkeypatch.setattr(learning, "run_one", lambda *a, **k: trained.append(a))
    argv = [*_two_tiny_seeds(tmp_path / "results", tmp_path / "runs"), *extra]
    with pytest.raises(SystemExit) as stop:
        learning._main(argv)
    assert stop.value.code == 2 and trained == []
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err


def test_table_reports_iqm_interval_worst_seed_and_share_at_target():
    """A mirror with five seeds: the IQM drops the best and worst seed, the share counts
    the seeds at or above the target, and a seed range expands."""
    def run(seed, score):
        return {"seed": seed, "env_steps": 3000, "train_seconds": 10.0, "benchmark": "b",
                "curve": [{"env_steps": 0, "cost_mean": 0.0, "score_mean": 0.0},
                          {"env_steps": 3000, "cost_mean": -score, "score_mean": score}]}

    scores = [900.0, 1600.0, 1700.0, 2000.0, 5000.0]
    text = learning.table({"hopper": [run(s, v) for s, v in enumerate(scores)]}, "cmd")
    row = next(line for line in text.splitlines() if line.startswith("| hopper"))
    cells = [c.strip() for c in row.split("|")]
    assert cells[4].startswith("1767 [")  # mean of 1600, 1700, 2000
    assert cells[5] == "900" and cells[6] == "4/5 (>= 1500)"
    assert learning._ints("0-4,7", "--seeds") == [0, 1, 2, 3, 4, 7]


def test_a_negative_target_counts_returns_above_it_and_scales_them_the_right_way():
    """Reacher's and pusher's returns are negative: -4 is better than the target -5, so
    the share counts it and the aggregate figure puts it above 1, and -10 below."""
    def run(seed, score):
        return {"seed": seed, "env_steps": 3000, "train_seconds": 10.0, "benchmark": "b",
                "curve": [{"env_steps": 0, "cost_mean": 0.0, "score_mean": -50.0},
                          {"env_steps": 3000, "cost_mean": -score, "score_mean": score}]}

    runs = {"gym-reacher": [run(0, -4.0), run(1, -5.0), run(2, -10.0)]}
    row = next(line for line in learning.table(runs, "cmd").splitlines()
               if line.startswith("| gym-reacher"))
    assert [c.strip() for c in row.split("|")][6] == "2/3 (>= -5)"
    mirrors, _ = learning.normalized_results(runs)
    assert mirrors["gym-reacher"].tolist() == [1.2, 1.0, 0.0]
    assert learning.target_ratio([3000.0], 1500.0).tolist() == [2.0]


def test_a_saved_run_with_the_former_sentinels_is_the_same_run_unset():
    """learning.json files written before None say horizon 0 and discount -1 for the
    task's values; --resume reuses such a run for a config that leaves them unset."""
    from mjrl.config import TrainConfig

    want = json.loads(json.dumps(TrainConfig(task="hopper").__dict__))
    saved = {**want, "horizon": 0, "discount": -1.0}
    assert learning._same_run(saved, want)
    assert not learning._same_run({**saved, "discount": 0.9}, want)
    assert not learning._same_run(saved, {**want, "horizon": 20})


def test_defaults_dir_replaces_the_tuned_defaults_and_the_table_names_the_algorithm(
        tmp_path, monkeypatch):
    """--defaults DIR reads DIR/<task>.toml on top of the built-in defaults (not
    tasks/<task>.toml); --plain-reinforce accepts it; the table names each algorithm."""
    folder = tmp_path / "reinforce"
    folder.mkdir()
    (folder / "point-mass-reach.toml").write_text("[train]\nlr = 0.02\ndiscount = 0.9\n")
    monkeypatch.chdir(tmp_path)
    args = learning.build_parser().parse_args(
        ["--defaults", str(folder), "--plain-reinforce", "--eval-episodes", "2"])
    cfg = learning.run_config("point-mass-reach", 1000, 3, args, record=False)
    # the tuned defaults set batch 32 and GAE(0.95); the folder's file does not
    assert (cfg.lr, cfg.discount, cfg.seed, cfg.gae_lambda, cfg.batch_episodes) == (
        0.02, 0.9, 3, 1.0, 64)
    none = learning.build_parser().parse_args(["--defaults", "none"])
    assert learning.run_config("point-mass-reach", 1000, 0, none, record=False).lr == 0.003
    run = {"seed": 0, "env_steps": 1000, "train_seconds": 1.0, "benchmark": "-",
           "config": cfg.__dict__,
           "curve": [{"env_steps": 0, "cost_mean": 2.0, "score_mean": None},
                     {"env_steps": 1000, "cost_mean": 1.0, "score_mean": None}]}
    text = learning.table({"point-mass-reach": [run]}, "cmd", str(folder))
    assert f"its defaults in `{folder}/<task>.toml`" in text
    assert ("| point-mass-reach | REINFORCE: cost-to-go minus an MLP baseline (standardized), "
            "Adam (lr 0.02); discount 0.9 from each step |") in text


def test_jobs_train_in_parallel_processes_what_one_job_trains(tmp_path, capsys):
    """--jobs 2 gives every run the numbers it gives alone, and the same table rows."""
    common = ["--tasks", "pendulum-swingup,dmc-pendulum-swingup", "--env-steps", "160",
              "--seeds", "0,1", "--eval-episodes", "2", "--curve-points", "2",
              "--threads", "1", "--set", "batch_episodes=4", "--set", "horizon=20"]
    got = {}
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        got[jobs] = learning.main([*common, "--jobs", str(jobs), "--out", str(out),
                                   "--runs-dir", str(tmp_path / f"runs{jobs}")])
        saved = json.loads((out / "learning.json").read_text())["runs"]
        assert {t: [r["seed"] for r in rs] for t, rs in saved.items()} == {
            "pendulum-swingup": [0, 1], "dmc-pendulum-swingup": [0, 1]}
    for task in got[1]:
        for alone, parallel in zip(got[1][task], got[2][task], strict=True):
            assert parallel["curve"] == alone["curve"]
            assert Path(parallel["run_dir"]).parent == tmp_path / "runs2"
    # every cell but the wall-clock, the third
    rows = {jobs: [ln.split("|")[1:3] + ln.split("|")[4:]
                   for ln in (tmp_path / f"jobs{jobs}" / "learning.md").read_text().splitlines()
                   if ln.startswith("| ") and "pendulum" in ln]
            for jobs in (1, 2)}
    assert rows[1] == rows[2] and rows[1]
