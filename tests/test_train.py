import numpy as np
import torch

from mjrl import checkpoint
from mjrl.config import TrainConfig
from mjrl.learner import build, evaluate, load_learner
from mjrl.train import train


def tiny(**kw):
    base = dict(task="pendulum-swingup", iterations=25, batch_episodes=32, horizon=100,
                lr=1e-2, eval_episodes=16, record_episodes=0, threads=1)
    return TrainConfig(**{**base, **kw})


def test_pendulum_cost_goes_down(tmp_path):
    cfg = tiny()
    before = evaluate(build(cfg), 32, threads=1).episode_cost.mean()
    result = train(cfg, tmp_path / "run", progress=False)
    after = evaluate(result.learner, 32, threads=1).episode_cost.mean()
    first = np.mean([m["cost_mean"] for m in result.metrics[:3]])
    last = np.mean([m["cost_mean"] for m in result.metrics[-3:]])
    assert last < 0.85 * first, (first, last)
    assert after < 0.85 * before, (float(before), float(after))


def test_checkpoint_round_trip_keeps_normalizer_statistics(tmp_path):
    cfg = tiny(iterations=2, batch_episodes=4, horizon=20)
    result = train(cfg, tmp_path / "run", progress=False)
    learner = result.learner
    assert float(learner.normalizer.count) == 2 * 4 * 20
    loaded = load_learner(tmp_path / "run")
    assert loaded.iteration == 2
    for name in ("mean", "var", "count"):
        torch.testing.assert_close(getattr(loaded.normalizer, name),
                                   getattr(learner.normalizer, name))
    for a, b in zip(loaded.policy.state_dict().values(),
                    learner.policy.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    for a, b in zip(loaded.baseline.state_dict().values(),
                    learner.baseline.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    assert loaded.config == cfg
    assert loaded.fit_gen.get_state().equal(learner.fit_gen.get_state())
    payload = checkpoint.load(tmp_path / "run" / "checkpoint.pt")
    assert payload["format_version"] == checkpoint.FORMAT_VERSION


def test_same_seed_same_numbers(tmp_path):
    cfg = tiny(iterations=2, batch_episodes=4, horizon=20)
    a = train(cfg, tmp_path / "a", progress=False)
    b = train(cfg, tmp_path / "b", progress=False)
    assert [m["cost_mean"] for m in a.metrics] == [m["cost_mean"] for m in b.metrics]
    for x, y in zip(a.learner.policy.parameters(), b.learner.policy.parameters(), strict=True):
        assert torch.equal(x, y)


def test_updates_use_update_threads_sampling_one_and_the_count_comes_back(tmp_path,
                                                                           monkeypatch):
    """The policy update runs on ``update_threads`` torch threads (1 by default, the
    same rounding on any machine), sampling on one, and train() leaves torch's thread
    count as it found it."""
    import importlib

    from mjrl import rollout

    learner_module = importlib.import_module("mjrl.learner")

    seen = {"update": set(), "sample": set()}
    update, run = learner_module.update, rollout._run

    def recorded_update(*args, **kwargs):
        seen["update"].add(torch.get_num_threads())
        return update(*args, **kwargs)

    def recorded_run(*args, **kwargs):
        seen["sample"].add(torch.get_num_threads())
        return run(*args, **kwargs)

    monkeypatch.setattr(learner_module, "update", recorded_update)
    monkeypatch.setattr(rollout, "_run", recorded_run)
    before = torch.get_num_threads()
    for threads in (1, 2):
        seen["update"].clear()
        cfg = TrainConfig(task="pendulum-swingup", iterations=2, batch_episodes=4, horizon=20,
                          threads=1, eval_episodes=1, record_episodes=0,
                          update_threads=threads)
        train(cfg, tmp_path / f"run{threads}", progress=False)
        assert seen["update"] == {threads}
        assert torch.get_num_threads() == before
    assert seen["sample"] == {1}


def _sequential(cfg, iterations):
    """The loop without the Trainer: iteration_step with the fit in line."""
    from mjrl.learner import iteration_step
    from mjrl.samplers import LocalSampler

    learner = build(cfg)
    sampler = LocalSampler(learner.task, cfg.batch_episodes, threads=1)
    try:
        return learner, [iteration_step(learner, sampler) for _ in range(iterations)]
    finally:
        sampler.close()


def test_the_fit_beside_sampling_gives_the_sequential_numbers(tmp_path, monkeypatch):
    import threading

    from mjrl.baselines import MLPBaseline

    where = []
    real = MLPBaseline.fit

    def fit(self, *args, **kw):
        where.append((threading.current_thread().name, torch.get_num_threads()))
        return real(self, *args, **kw)

    monkeypatch.setattr(MLPBaseline, "fit", fit)
    for task in ("pendulum-swingup", "hopper"):  # whole episodes; slots kept busy
        cfg = tiny(task=task, iterations=4, batch_episodes=8, horizon=40, optimizer="npg",
                   checkpoint_every=3)
        where.clear()
        result = train(cfg, tmp_path / task, progress=False)
        assert [w for w in where] == [(where[0][0], 1)] * 4
        assert where[0][0].startswith("mjrl-fit")  # beside sampling, one torch thread
        where.clear()
        learner, metrics = _sequential(cfg, 4)
        assert where[0][0] == threading.current_thread().name
        for key in ("cost_mean", "explained_variance", "kl", "loss"):
            assert [m[key] for m in result.metrics] == [m[key] for m in metrics], key
        for a, b in ((result.learner.policy, learner.policy),
                     (result.learner.baseline, learner.baseline)):
            for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(),
                                         strict=True):
                assert torch.equal(x, y), name
        # the checkpoint holds the baseline fitted on the last batch
        saved = checkpoint.load(tmp_path / task)["baseline"]
        for name, x in learner.baseline.state_dict().items():
            assert torch.equal(saved[name], x), name


def test_an_error_in_the_fit_beside_sampling_stops_the_run(tmp_path, monkeypatch):
    import pytest

    from mjrl.baselines import MLPBaseline

    calls = []

    def fit(self, *args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("the fit failed")
        return 0.0

    monkeypatch.setattr(MLPBaseline, "fit", fit)
    with pytest.raises(RuntimeError, match="the fit failed"):
        train(tiny(iterations=5, batch_episodes=4, horizon=20), tmp_path / "run",
              progress=False)
    assert len(calls) == 2  # raised at the next join: before iteration 3's prediction


def test_recordings_beside_training_change_nothing(tmp_path, monkeypatch):
    import threading

    import mjrl.learner
    from mjrl.viz import readback

    where = []
    real = mjrl.learner.evaluate

    def evaluate(learner, *args, **kw):
        where.append(threading.current_thread().name)
        return real(learner, *args, **kw)

    monkeypatch.setattr("mjrl.viz.recorder.evaluate", evaluate)
    cfg = tiny(iterations=4, batch_episodes=4, horizon=20, eval_episodes=1)
    plain = train(cfg, tmp_path / "plain", progress=False)
    recorded = train(tiny(iterations=4, batch_episodes=4, horizon=20, eval_episodes=1,
                          record_every=1, record_episodes=2), tmp_path / "rec", progress=False)
    assert [m["cost_mean"] for m in recorded.metrics] == [m["cost_mean"] for m in plain.metrics]
    for a, b in zip(plain.learner.policy.parameters(), recorded.learner.policy.parameters(),
                    strict=True):
        assert torch.equal(a, b)
    # iterations 1-4 beside training, then the final policy (iteration 4, already recorded)
    assert where[:4] == ["mjrl-record_0"] * 4
    entities = readback.entity_paths(tmp_path / "rec" / "episodes.rrd")
    assert sorted(e for e in entities if e.count("/") == 3 and e.startswith("/episodes/")) \
        == [f"/episodes/iter{i}/ep{e}" for i in (1, 2, 3, 4) for e in (0, 1)]
