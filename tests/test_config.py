"""TrainConfig: unset options (the task's value), sections, and configs of older runs."""

from __future__ import annotations

import json
import shutil
import tomllib
from dataclasses import fields
from pathlib import Path

from mjrl import checkpoint
from mjrl.cli import build_parser, config_from_args
from mjrl.config import SECTIONS, TrainConfig, for_task, load_toml, to_toml
from mjrl.learner import config_of, load_learner
from mjrl.train import resume

LEGACY = Path(__file__).parent / "data" / "legacy-run"
TIMINGS = ("sample_seconds", "iteration_seconds", "wall_seconds")


def _settings(text: str) -> dict:
    return tomllib.loads(text)["train"]


def test_every_option_has_a_section_and_the_written_config_groups_them():
    assert {f.metadata["section"] for f in fields(TrainConfig)} == set(SECTIONS)
    text = to_toml(TrainConfig(task="pendulum-swingup", discount=0.9))
    headers = [line for line in text.splitlines() if line.startswith("# --- ")]
    assert headers == [f"# --- {title} ---" for title in SECTIONS.values()]
    # an unset option is left out (TOML has no null), with a comment; the rest are there
    settings = _settings(text)
    assert "horizon" not in settings and "# horizon: unset, the task's value" in text
    assert settings["discount"] == 0.9 and len(settings) == len(fields(TrainConfig)) - 1


def test_a_written_config_reads_back_to_the_same_config(tmp_path):
    for cfg in (TrainConfig(), TrainConfig(horizon=30, discount=0.5, task="hopper")):
        (tmp_path / "c.toml").write_text(to_toml(cfg))
        assert load_toml(tmp_path / "c.toml") == cfg


def test_a_run_config_given_as_config_keeps_its_unset_options(tmp_path):
    """pendulum-swingup's tuned defaults set discount = 0.95; a run that chose the
    task's discount (unset) writes a config.toml without it, and that file as
    --config trains with the task's discount again, not the tuned one."""
    args = ["train", "pendulum-swingup", "--discount", "task"]
    cfg = config_from_args(build_parser().parse_args(args))
    assert cfg.discount is None and for_task("pendulum-swingup").discount == 0.95
    (tmp_path / "config.toml").write_text(to_toml(cfg))
    again = config_from_args(build_parser().parse_args(
        ["train", "--config", str(tmp_path / "config.toml")]))
    assert again == cfg
    # a hand-written file that leaves discount out gets the tuned default
    (tmp_path / "mine.toml").write_text('task = "pendulum-swingup"\n')
    mine = config_from_args(build_parser().parse_args(["train", "--config",
                                                       str(tmp_path / "mine.toml")]))
    assert mine.discount == 0.95


def test_a_run_written_with_the_former_sentinels_resumes_as_unset(tmp_path):
    """A run of mjrl before None (config.toml and checkpoint say horizon = 0 and
    discount = -1.0; tests/data/legacy-run) loads with both unset, and resumes as
    the same run with its config written as mjrl writes it now."""
    old, converted = tmp_path / "old", tmp_path / "converted"
    shutil.copytree(LEGACY, old)
    shutil.copytree(LEGACY, converted)
    saved = _settings((old / "config.toml").read_text())
    assert (saved["horizon"], saved["discount"]) == (0, -1.0)
    payload = checkpoint.load(converted)
    assert "rng" in payload and "action_gen" in payload
    cfg = config_of(payload)
    assert (cfg.horizon, cfg.discount) == (None, None)
    learner = load_learner(old)
    assert (learner.horizon, learner.discount) == (learner.task.horizon, learner.task.discount)
    payload["config"] = to_toml(cfg)
    checkpoint.save(converted / checkpoint.NAME, payload)
    runs = [resume(d, {"iterations": 3, "threads": 1}, progress=False)
            for d in (old, converted)]
    a, b = ([{k: v for k, v in m.items() if k not in TIMINGS} for m in r.metrics]
            for r in runs)
    assert len(a) == 3 and a == b
    rewritten = _settings((old / "config.toml").read_text())
    assert "horizon" not in rewritten and "discount" not in rewritten
    # the first two iterations are the old run's own lines
    lines = [json.loads(x) for x in (LEGACY / "metrics.jsonl").read_text().splitlines()]
    assert a[:2] == [{k: v for k, v in m.items() if k not in TIMINGS} for m in lines]


def test_a_run_from_before_slots_and_fisher_shares_resumes_with_its_algorithm():
    """A checkpoint whose config predates `sampling` and `npg_fisher_fraction` resumes
    sampling whole episodes with the Fisher over every step, as it was trained."""
    payload = checkpoint.load(LEGACY)
    saved = tomllib.loads(payload["config"])["train"]
    assert "sampling" not in saved and "npg_fisher_fraction" not in saved
    cfg = config_of(payload)
    assert (cfg.sampling, cfg.npg_fisher_fraction) == ("episodes", 1.0)
    new = config_of({"config": to_toml(TrainConfig())})
    assert (new.sampling, new.npg_fisher_fraction) == ("auto", 0.2)
