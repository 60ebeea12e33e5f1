"""bench/learning.py runs end to end at a tiny budget and writes its table and curves."""

import json
import sys
from pathlib import Path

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
    rows = [line for line in text.splitlines() if line.startswith("| ")][1:]
    assert [r.split("|")[1].strip() for r in rows] == ["pendulum-swingup",
                                                       "dmc-pendulum-swingup"]
    assert "CleanRL" not in rows[1] and "report what it reaches" in rows[1]
    for task in runs:
        png = out / f"learning-{task}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    saved = json.loads((out / "learning.json").read_text())
    assert saved["runs"]["pendulum-swingup"][1]["seed"] == 1
    # the saved run config records the tuned defaults overridden by --set
    cfg = saved["runs"]["pendulum-swingup"][0]["config"]
    # the budget is a step budget: iterations only bound it (>= 1 step per episode)
    assert cfg["batch_episodes"] == 4 and cfg["max_env_steps"] == 160
    assert cfg["iterations"] == 40
