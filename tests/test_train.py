import numpy as np
import torch

from mjrl import checkpoint
from mjrl.config import TrainConfig
from mjrl.train import build, evaluate, load_learner, train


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
    assert loaded.rng.bit_generator.state == learner.rng.bit_generator.state
    payload = checkpoint.load(tmp_path / "run" / "checkpoint.pt")
    assert payload["format_version"] == checkpoint.FORMAT_VERSION


def test_same_seed_same_numbers(tmp_path):
    cfg = tiny(iterations=2, batch_episodes=4, horizon=20)
    a = train(cfg, tmp_path / "a", progress=False)
    b = train(cfg, tmp_path / "b", progress=False)
    assert [m["cost_mean"] for m in a.metrics] == [m["cost_mean"] for m in b.metrics]
    for x, y in zip(a.learner.policy.parameters(), b.learner.policy.parameters(), strict=True):
        assert torch.equal(x, y)
