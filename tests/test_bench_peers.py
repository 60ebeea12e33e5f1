"""bench/peers.py: the evaluation protocol, the stop rule, the ratios, and a tiny run of
every method on both envs (speed is not asserted)."""

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mjrl.errors import user_error_exit

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import peers  # noqa: E402

SB3, SB3_MSG = peers.sb3_status()
needs_sb3 = pytest.mark.skipif(
    not SB3, reason=f"stable-baselines3 is {SB3_MSG}; install the peers extra: "
    "pip install -e '.[peers]'")


class FakeEvaluation:
    """Per call, the next score of a list as the mean of two episodes' returns (score - 1
    and score + 1); each call takes ``seconds``."""

    def __init__(self, scores, seconds=0.0):
        self.scores, self.seconds, self.calls = list(scores), seconds, 0

    def __call__(self, act):
        time.sleep(self.seconds)
        self.calls += 1
        score = self.scores.pop(0)
        return np.array([score - 1.0, score + 1.0]), np.array([10, 20])


def test_progress_evaluates_at_each_multiple_and_stops_at_the_threshold():
    ev = FakeEvaluation([1.0, 3.0, 9.0], seconds=0.05)
    p = peers.Progress(ev, threshold=5.0, eval_every=100, max_env_steps=10_000,
                       max_seconds=1e6)
    p.start()
    assert not p.check(99, None) and ev.calls == 0
    assert not p.check(100, None) and ev.calls == 1
    assert not p.check(150, None) and ev.calls == 1
    assert not p.check(320, None) and ev.calls == 2  # past 200 and 300: one evaluation
    assert not p.check(399, None) and ev.calls == 2
    assert p.check(400, None) and p.stopped == "threshold"
    assert [c["env_steps"] for c in p.curve] == [100, 320, 400]
    assert p.curve[-1]["score_mean"] == 9.0 and p.curve[-1]["score_std"] == 1.0
    assert p.curve[-1]["episode_length"] == 15.0
    r = p.result()
    assert r["reached"] and r["env_steps_to_threshold"] == 400 and r["env_steps"] == 400
    # the evaluations (3 x 0.05 s) are not training time
    assert p.eval_seconds >= 0.15 and r["train_seconds"] < 0.1
    assert r["seconds_to_threshold"] == r["train_seconds"]


def test_progress_ends_at_the_budget_with_a_last_evaluation():
    p = peers.Progress(FakeEvaluation([1.0, 2.0, 3.0]), threshold=5.0, eval_every=100,
                       max_env_steps=250, max_seconds=1e6)
    p.start()
    assert not p.check(100, None) and not p.check(200, None)
    assert p.check(260, None) and p.stopped == "max env steps (250)"
    assert [c["env_steps"] for c in p.curve] == [100, 200, 260]
    r = p.result()
    assert not r["reached"] and r["seconds_to_threshold"] is None
    assert r["final_score"] == 3.0  # the last evaluation's
    # the seconds budget too, and reaching the threshold on that evaluation wins
    p = peers.Progress(FakeEvaluation([9.0, 9.0]), threshold=5.0, eval_every=10**6,
                       max_env_steps=10**6, max_seconds=0.0)
    p.start()
    assert p.check(7, None) and p.stopped == "threshold" and p.curve[0]["env_steps"] == 7
    # with --train-past-threshold the run goes on to its budget
    p = peers.Progress(FakeEvaluation([9.0, 9.0, 9.0]), threshold=5.0, eval_every=100,
                       max_env_steps=200, max_seconds=1e6, stop_at_threshold=False)
    p.start()
    assert not p.check(100, None) and p.reached["env_steps"] == 100
    assert p.check(200, None) and p.stopped == "max env steps (200)"


def test_progress_finish_evaluates_a_policy_not_yet_evaluated():
    ev = FakeEvaluation([1.0, 2.0, 3.0])
    p = peers.Progress(ev, threshold=5.0, eval_every=100, max_env_steps=1000, max_seconds=1e6)
    p.start()
    p.check(100, None)
    p.finish(None, "own budget")
    assert ev.calls == 1 and p.stopped == "own budget"  # the last check was evaluated
    p.check(150, None)
    p.finish(None, "own budget")
    assert ev.calls == 2 and p.curve[-1]["env_steps"] == 150


def _run(method, env, seed, seconds, reached):
    return {"method": method, "env": env, "seed": seed, "train_seconds": seconds * 2,
            "reached": reached, "seconds_to_threshold": seconds if reached else None}


def test_ratios_pair_mjrl_with_each_peer_on_the_same_env_and_seed():
    runs = [_run("mjrl", "Hopper-v5", 0, 10.0, True), _run("ppo", "Hopper-v5", 0, 400.0, True),
            _run("a2c", "Hopper-v5", 0, 40.0, False),
            _run("mjrl", "HalfCheetah-v5", 0, 5.0, False),
            _run("ppo", "HalfCheetah-v5", 0, 50.0, True)]
    rows = {(r["peer"], r["env"]): r for r in peers.ratios(runs)}
    assert set(rows) == {("ppo", "Hopper-v5"), ("a2c", "Hopper-v5"), ("ppo", "HalfCheetah-v5")}
    assert rows["ppo", "Hopper-v5"]["ratio"] == 10.0 / 400.0
    # A2C never reached it: its whole training (80 s) bounds the ratio
    assert rows["a2c", "Hopper-v5"]["ratio"] is None
    assert rows["a2c", "Hopper-v5"]["bound"] == 10.0 / 80.0
    assert rows["ppo", "HalfCheetah-v5"]["ratio"] is None
    assert rows["ppo", "HalfCheetah-v5"]["bound"] is None
    text = peers.ratio_lines(peers.ratios(runs))
    assert "| 0.0250 (1/40.0) | <= 1/20 | yes |" in text
    assert "< 0.1250 (SB3 A2C did not reach it) | <= 1/5 | yes |" in text
    assert "n/a (mjrl did not reach it) | <= 1/20 | no |" in text


def test_gymnasium_evaluation_of_an_mjrl_policy_is_mjrls_own(tmp_path):
    """The benchmark scores mjrl's policy on gymnasium's Hopper-v5 exactly as mjrl scores
    it on its mirror (same initial states, same actions): the normalizer, the mean
    action and the unclipped control all carry over."""
    import mjrl
    from mjrl.learner import evaluate

    cfg = peers.mjrl_config("Hopper-v5", 0, 400, {"batch_episodes": "2"})
    result = mjrl.train(cfg, tmp_path / "run", progress=False)
    learner = result.learner
    assert float(learner.normalizer.count) > 0  # the normalization is exercised

    class Trainer:
        pass

    trainer = Trainer()
    trainer.learner = learner
    evaluation = peers.Evaluation("Hopper-v5", 3)
    returns, lengths = evaluation(peers._mjrl_actor(trainer))
    evaluation.close()
    own = [evaluate(learner, 1, seed=peers.EVAL_SEED + k) for k in range(3)]
    own_returns = [-float(traj.episode_cost[0]) for traj in own]
    assert len(set(own_returns)) == 3  # different initial states
    np.testing.assert_allclose(returns, own_returns, rtol=1e-6)  # float32 costs in mjrl
    # the hopper falls (an untrained policy): the episodes end at the same step
    assert list(lengths) == [int(traj.mask.sum()) for traj in own] and max(lengths) < 1000


def test_mjrl_runs_with_room_for_the_budget():
    cfg = peers.mjrl_config("HalfCheetah-v5", 3, 5_000_000, {})
    # the tuned defaults (npg, 32 episodes), their constant step size, the budget raised
    assert (cfg.task, cfg.seed, cfg.optimizer, cfg.batch_episodes) == ("half-cheetah", 3,
                                                                       "npg", 32)
    assert cfg.max_env_steps == 5_000_000 and cfg.iterations * 32 >= 5_000_000
    assert cfg.record_episodes == 0
    cfg = peers.mjrl_config("Hopper-v5", 0, 1000, {"lr_schedule": "linear"})
    assert cfg.max_env_steps == 3_000_000  # a schedule keeps the tuned budget


@pytest.mark.parametrize("argv, says", [
    (["--envs", "HalfCheetah-v5,Ant-v5"], "--envs 'HalfCheetah-v5,Ant-v5': unknown 'Ant-v5'"),
    (["--methods", "mjrl,sac"], "--methods 'mjrl,sac': unknown 'sac'; choose from mjrl, ppo"),
    (["--threshold", "1,2,3"], "--threshold '1,2,3' is invalid: give one number, or one per"),
    (["--seeds", "0,x"], "--seeds '0,x' is invalid"),
    (["--eval-every", "0"], "must be at least 1"),
    (["--sb3-threads", "-1"], "--sb3-threads must be 0"),
    (["--mjrl-set", "batch_episodes"], "--mjrl-set 'batch_episodes' is invalid"),
    (["--mjrl-set", "batch_episode=4"], "unknown config key 'batch_episode'"),
])
def test_bad_options_are_one_line_and_status_2(argv, says, capsys):
    from mjrl.cli import main

    assert user_error_exit("peers", peers.main, argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("peers: ") and says in err[0]
    assert main(["bench", "peers", *argv]) == 2  # `mjrl bench peers` says the same
    assert capsys.readouterr().err.strip() == err[0]


def test_without_sb3_the_peers_ask_for_the_extra(monkeypatch, capsys):
    monkeypatch.setattr(peers, "sb3_status", lambda: (False, "not importable: ImportError"))
    assert user_error_exit("peers", peers.main, ["--methods", "mjrl,a2c"]) == 2
    err = capsys.readouterr().err
    assert "pip install -e \".[peers]\", or pass --methods mjrl" in err


@needs_sb3
@pytest.mark.slow
def test_quick_run_measures_every_method_on_both_envs(tmp_path, capsys):
    """Every method trains on both envs; HalfCheetah's threshold is reached by any
    policy (at the first evaluation), Hopper's by none (the run ends at its budget)."""
    path = tmp_path / "peers.json"
    # --max-seconds far above --quick's 60 s: on a loaded machine SB3 A2C's 2,000 steps
    # took 61 s, and the step budget, not the clock, must end each Hopper run.
    out = peers.main(["--quick", "--max-seconds", "3600", "--mjrl-set", "batch_episodes=2",
                      "--threshold=-1e9,1e9", "--json", str(path)])
    runs = {(r["method"], r["env"]): r for r in out["runs"]}
    assert set(runs) == {(m, e) for m in ("mjrl", "ppo", "a2c")
                         for e in ("HalfCheetah-v5", "Hopper-v5")}
    for r in runs.values():
        assert r["train_seconds"] > 0 and r["env_steps_per_second"] > 0
        assert math.isfinite(r["final_score"]) and r["eval_seconds"] > 0
        assert all(math.isfinite(c["score_mean"]) for c in r["curve"])
        assert all(1 <= c["episode_length"] <= 1000 for c in r["curve"])
    for method in ("ppo", "a2c"):  # SB3 evaluates at exact multiples of 1,000 steps
        cheetah, hopper = runs[method, "HalfCheetah-v5"], runs[method, "Hopper-v5"]
        assert cheetah["reached"] and cheetah["env_steps_to_threshold"] == 1000
        assert cheetah["stopped"] == "threshold" and cheetah["env_steps"] == 1000
        assert not hopper["reached"] and hopper["stopped"] == "max env steps (2,000)"
        assert [c["env_steps"] for c in hopper["curve"]] == [1000, 2000]
    # mjrl evaluates after its first iteration past each multiple: 2 x 1000 steps here
    cheetah, hopper = runs["mjrl", "HalfCheetah-v5"], runs["mjrl", "Hopper-v5"]
    assert cheetah["reached"] and cheetah["env_steps_to_threshold"] == 2000
    assert cheetah["config"]["batch_episodes"] == 2 and cheetah["config"]["optimizer"] == "npg"
    assert not hopper["reached"] and hopper["env_steps"] >= 2000
    assert hopper["stopped"] == "max env steps (2,000)"
    assert runs["ppo", "Hopper-v5"]["hyperparams"]["learning_rate"] == 9.80828e-05
    assert runs["ppo", "Hopper-v5"]["zoo"]["normalize"] == {"gamma": 0.999}

    text = capsys.readouterr().out
    assert "| SB3 A2C | Hopper-v5 (>= 1e+09) | 0 |" in text
    assert "not reached within 2,000 env steps" in text
    assert "mean return of 2 deterministic episodes on gymnasium's own env" in text
    ratio = {(r["peer"], r["env"]): r for r in out["ratios"]}
    assert ratio["ppo", "HalfCheetah-v5"]["ratio"] == pytest.approx(
        cheetah["seconds_to_threshold"] / runs["ppo", "HalfCheetah-v5"]["seconds_to_threshold"])
    assert ratio["a2c", "Hopper-v5"]["ratio"] is None
    saved = json.loads(path.read_text())
    assert len(saved["runs"]) == 6 and saved["options"]["eval_episodes"] == 2
