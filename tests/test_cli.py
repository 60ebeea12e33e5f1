import json
import tomllib

from mjrl.config import TrainConfig, load_toml, to_toml

TINY = ["--iterations", "2", "--batch-episodes", "4", "--horizon", "20", "--threads", "1",
        "--eval-episodes", "2", "--record-episodes", "1", "--no-progress"]


def test_train_then_eval_end_to_end(run_mjrl, tmp_path):
    proc = run_mjrl("train", "pendulum-swingup", "--out", "run", *TINY, check=True)
    run = tmp_path / "run"
    assert "mean episode cost" in proc.stdout
    for name in ("config.toml", "metrics.jsonl", "checkpoint.pt", "episodes.rrd"):
        assert (run / name).is_file(), name
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["iteration"] for line in lines] == [1, 2]
    cfg = load_toml(run / "config.toml")
    assert cfg.task == "pendulum-swingup" and cfg.iterations == 2
    proc = run_mjrl("eval", "run", "--episodes", "3", check=True)
    assert "over 3 episodes" in proc.stdout and "+-" in proc.stdout


def test_default_run_directory(run_mjrl, tmp_path):
    run_mjrl("train", *TINY, check=True)
    runs = list((tmp_path / "runs").iterdir())
    assert len(runs) == 1 and runs[0].name.startswith("cartpole-swingup-")


def test_unknown_task_is_one_line_exit_2(run_mjrl, tmp_path):
    proc = run_mjrl("train", "--task", "no-such-task")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "no-such-task" in lines[0] and "cartpole-swingup" in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "runs").exists()


def test_close_task_name_is_suggested(run_mjrl):
    proc = run_mjrl("train", "cartpole-swingupp")
    assert proc.returncode == 2 and "Did you mean 'cartpole-swingup'" in proc.stderr


def test_bad_values_and_unknown_keys(run_mjrl, tmp_path):
    proc = run_mjrl("train", "point-mass-reach", "--lr", "-1")
    assert proc.returncode == 2 and "lr" in proc.stderr and "positive" in proc.stderr
    (tmp_path / "bad.toml").write_text("[train]\nlearning_rate = 0.1\n")
    proc = run_mjrl("train", "--config", "bad.toml")
    assert proc.returncode == 2 and "learning_rate" in proc.stderr
    (tmp_path / "broken.toml").write_text("iterations = = 3\n")
    proc = run_mjrl("train", "--config", "broken.toml")
    assert proc.returncode == 2 and "not valid TOML" in proc.stderr
    proc = run_mjrl("train", "--no-such-flag")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


def test_existing_run_dir_is_refused(run_mjrl, tmp_path):
    run_mjrl("train", "pendulum-swingup", "--out", "run", *TINY, check=True)
    before = (tmp_path / "run" / "metrics.jsonl").read_text()
    proc = run_mjrl("train", "pendulum-swingup", "--out", "run", *TINY)
    assert proc.returncode == 2 and "--overwrite" in proc.stderr
    assert (tmp_path / "run" / "metrics.jsonl").read_text() == before


def test_eval_of_missing_run(run_mjrl):
    proc = run_mjrl("eval", "nowhere")
    assert proc.returncode == 2 and "does not exist" in proc.stderr


def test_help_lists_options(run_mjrl):
    out = run_mjrl("train", "--help", check=True).stdout
    for flag in ("--iterations", "--batch-episodes", "--seed", "--lr", "--config"):
        assert flag in out


def test_config_toml_round_trip():
    cfg = TrainConfig(task="pendulum-swingup", hidden=[8, 9], lr=0.5, normalize_obs=False)
    assert TrainConfig().with_overrides(tomllib.loads(to_toml(cfg))["train"]) == cfg


def test_lr_with_npg_is_refused_not_ignored(tmp_path, capsys, monkeypatch):
    """half-cheetah's defaults use npg, whose step is npg_delta: a --lr would do nothing."""
    from mjrl.cli import main

    monkeypatch.chdir(tmp_path)
    small = ["--iterations", "1", "--batch-episodes", "1", "--horizon", "5", "--no-progress"]
    assert main(["train", "half-cheetah", "--lr", "0.01", *small]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tasks/half-cheetah.toml" in err[0] and "--npg-delta" in err[0]
    assert main(["train", "pendulum-swingup", "--optimizer", "npg", "--lr", "0.01", *small]) == 2
    assert "(from the command line)" in capsys.readouterr().err
    (tmp_path / "mine.toml").write_text('optimizer = "npg"\n')
    assert main(["train", "pendulum-swingup", "--config", "mine.toml", "--lr", "0.01",
                 *small]) == 2
    assert "(from mine.toml)" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()
    # lr from a config file (a saved run's config.toml lists every option) is not refused
    (tmp_path / "saved.toml").write_text('optimizer = "npg"\nlr = 0.01\n')
    from mjrl.cli import build_parser, config_from_args

    args = build_parser().parse_args(["train", "pendulum-swingup", "--config", "saved.toml"])
    assert config_from_args(args).optimizer == "npg"
