"""mjrl plot: the learning curves of several runs in one figure, seeds grouped."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from PIL import Image

from mjrl import cli
from mjrl.viz import plots

TINY = ["--iterations", "3", "--batch-episodes", "2", "--horizon", "20", "--eval-episodes",
        "1", "--record-episodes", "0", "--threads", "1", "--no-progress"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two configs x 3 seeds of pendulum-swingup (its tuned npg, and adam), tiny budgets,
    in one folder; and one run of a mirror."""
    root = tmp_path_factory.mktemp("runs")
    for seed in range(3):
        for name, flags in (("npg", []), ("adam", ["--optimizer", "adam"])):
            out = root / "compare" / f"{name}-seed{seed}"
            assert cli.main(["train", "pendulum-swingup", *flags, "--seed", str(seed),
                             *TINY, "--out", str(out)]) == 0
    assert cli.main(["train", "dmc-pendulum-swingup", *TINY, "--out",
                     str(root / "mirror")]) == 0
    return root


def colored(png, color: str, tol: int = 40) -> int:
    """Pixels of the picture within ``tol`` of matplotlib's named ``color``."""
    from matplotlib.colors import to_rgb

    rgb = np.array(Image.open(png).convert("RGB"), dtype=int)
    target = np.array(to_rgb(color)) * 255
    return int((np.abs(rgb - target).max(-1) < tol).sum())


def test_two_configs_of_three_seeds_are_two_groups(runs, tmp_path, capsys):
    out = tmp_path / "curves.png"
    assert cli.main(["plot", str(runs / "compare"), "--out", str(out)]) == 0
    line = capsys.readouterr().out
    assert "cost curves of 6 runs in 2 group(s)" in line
    assert "optimizer=npg (3)" in line and "optimizer=adam (3)" in line
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # both groups are drawn, in the first two colors of the cycle
    assert colored(out, "tab:blue") > 200 and colored(out, "tab:orange") > 200
    groups, metric = plots.runs_figure(plots.find_runs(sorted((runs / "compare").iterdir())),
                                       tmp_path / "again.png")
    assert metric == "cost" and sorted(len(g) for g in groups.values()) == [3, 3]


def test_a_mirror_plots_its_score_and_tasks_label_the_groups(runs, tmp_path, capsys):
    out = tmp_path / "score.png"
    assert cli.main(["plot", str(runs / "mirror"), "--out", str(out)]) == 0
    assert "score curves of 1 runs in 1 group(s)" in capsys.readouterr().out
    groups, metric = plots.runs_figure(
        plots.find_runs([runs / "mirror", runs / "compare" / "npg-seed0"]), out)
    assert metric == "cost"  # not every run has a score
    assert any(label.startswith("task=dmc-pendulum-swingup") for label in groups)
    assert cli.main(["plot", str(runs / "compare"), "--metric", "score", "--out",
                     str(out)]) == 2
    assert "mirrors no benchmark" in capsys.readouterr().err


def test_the_band_is_the_interquartile_range_on_a_common_grid():
    x = np.array([0.0, 10.0])
    curves = [(x, np.array([0.0, 4.0 * k])) for k in range(5)] + [
        (np.array([2.0, 5.0, 8.0]), np.array([1.0, 1.0, 1.0]))]
    grid, q25, q50, q75 = plots.seed_band(curves, points=4)
    np.testing.assert_allclose(grid, [2, 4, 6, 8])  # every seed covers [2, 8]
    at = np.array([[0.4 * k * g for k in range(5)] + [1.0] for g in grid])
    np.testing.assert_allclose(q50, np.median(at, axis=1))
    np.testing.assert_allclose(q25, np.percentile(at, 25, axis=1))
    np.testing.assert_allclose(q75, np.percentile(at, 75, axis=1))


def test_mistakes_and_a_missing_matplotlib_are_one_line(runs, tmp_path, capsys, monkeypatch):
    assert cli.main(["plot", str(tmp_path / "nowhere")]) == 2
    assert "not a run directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli.main(["plot", str(tmp_path / "empty")]) == 2
    assert "holds no metrics.jsonl" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if not installed
    assert cli.main(["plot", str(runs / "mirror"), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'mjrl[plot]'" in err
