"""bench/pomdp.py trains the five variants alike and writes its table, curves and json."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import pomdp  # noqa: E402


def test_pomdp_bench_trains_each_variant_under_its_observation_model(tmp_path):
    out = tmp_path / "results"
    argv = ["--defaults", "none", "--env-steps", "80", "--seeds", "0", "--obs-noise", "0.5",
            "--set", "batch_episodes=4", "--set", "horizon=10", "--eval-episodes", "2",
            "--curve-points", "2", "--threads", "1", "--out", str(out),
            "--runs-dir", str(tmp_path / "runs")]
    runs = pomdp.main(argv)
    labels = ["full state, MLP", "positions only, MLP (memoryless)", "positions only, GRU",
              "noise 0.5, MLP (memoryless)", "noise 0.5, GRU"]
    assert list(runs) == labels
    configs = [rs[0]["config"] for rs in runs.values()]
    assert [(c["policy"], c["task_options"]) for c in configs] == [
        ("mlp", []), ("mlp", ["obs=positions"]), ("gru", ["obs=positions"]),
        ("mlp", ["obs_noise=0.5"]), ("gru", ["obs_noise=0.5"])]
    # everything else is the same: budget, seed, optimizer, estimator
    rest = [{k: v for k, v in c.items() if k not in ("policy", "task_options")}
            for c in configs]
    assert all(r == rest[0] for r in rest)
    text = (out / "pomdp.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line]
    assert [r.split("|")[1].strip() for r in rows[1:]] == [
        "full state", "positions only", "positions only", "noise 0.5", "noise 0.5"]
    assert "REINFORCE: cost-to-go minus an MLP baseline" in text
    full = runs["full state, MLP"][0]["curve"]  # the reference recovers all of its own gain
    improved = full[-1]["cost_mean"] < full[0]["cost_mean"]
    assert rows[1].split("|")[-2].strip() == ("1.00" if improved else "nan")
    assert (out / "pomdp-pendulum-swingup.png").read_bytes()[:4] == b"\x89PNG"
    saved = json.loads((out / "pomdp.json").read_text())
    assert set(saved["runs"]) == set(labels)


def test_the_share_of_the_full_state_gain_comes_from_the_iqms():
    def run(seed, final):
        return {"seed": seed, "curve": [{"cost_mean": 200.0}, {"cost_mean": final}]}

    variant_list = pomdp.variants(0.1, "gru")
    runs = {variant_list[0]["label"]: [run(s, v) for s, v in enumerate([40, 50, 60])],
            variant_list[1]["label"]: [run(s, v) for s, v in enumerate([180, 190, 170])],
            variant_list[2]["label"]: [run(s, v) for s, v in enumerate([60, 70, 80])]}
    rows = pomdp.summary(runs, variant_list)
    assert [r["iqm"] for r in rows] == [50, 180, 70]
    assert [round(r["share"], 4) for r in rows] == [1.0, 0.1333, 0.8667]  # 20/150, 130/150


def test_an_interrupt_is_one_line_and_keeps_the_finished_runs(tmp_path, monkeypatch, capsys):
    import pytest

    from mjrl.errors import TrainingInterrupted

    out = tmp_path / "results"
    argv = ["--defaults", "none", "--env-steps", "40", "--seeds", "0", "--set",
            "batch_episodes=4", "--set", "horizon=10", "--eval-episodes", "1",
            "--curve-points", "1", "--threads", "1", "--out", str(out),
            "--runs-dir", str(tmp_path / "runs")]
    real = pomdp.learning.run_one
    calls = []

    def sigterm_on_the_second_run(*a, **k):
        calls.append(1)
        if len(calls) == 2:  # as train() raises it after checkpointing
            raise TrainingInterrupted(15, tmp_path / "runs" / "v1", 0)
        return real(*a, **k)

    monkeypatch.setattr(pomdp.learning, "run_one", sigterm_on_the_second_run)
    with pytest.raises(SystemExit) as stop:
        pomdp._main(argv)
    assert stop.value.code == 128 + 15
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pomdp: interrupted by SIGTERM")
    assert "--resume" in err[0]
    saved = json.loads((out / "pomdp.json").read_text())
    assert [r["seed"] for r in saved["runs"]["full state, MLP"]] == [0]
