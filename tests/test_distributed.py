"""Distributed sampling: per-episode seeds, local vs Ray equality, worker failure.

One local Ray session (``ray.init(num_cpus=2)``) is shared by the module; the
Ray samplers (actors) are shared too, since starting an actor costs seconds.
"""

import dataclasses
import logging

import numpy as np
import pytest
import ray
import torch

from mjrl import registry
from mjrl.config import TrainConfig
from mjrl.distributed import RaySampler, concat
from mjrl.errors import ConfigError
from mjrl.learner import build, iteration_step
from mjrl.samplers import LocalSampler
from mjrl.seeding import EpisodeSeeds, SlotSeeds
from mjrl.train import resume, train

N, H, ITERS = 8, 15, 3


def cfg(**kw):
    base = dict(task="pendulum-swingup", iterations=ITERS, batch_episodes=N, horizon=H,
                threads=1, eval_episodes=2, record_episodes=0, baseline_epochs=2)
    return TrainConfig(**{**base, **kw})


class Recording:
    """Wraps a sampler and keeps every batch it returns."""

    def __init__(self, sampler):
        self.sampler, self.batches = sampler, []

    def sample(self, *args):
        traj = self.sampler.sample(*args)
        self.batches.append(traj)
        return traj

    @property
    def last(self):
        return getattr(self.sampler, "last", {})


def run(sampler, iterations=ITERS):
    learner = build(cfg())
    rec = Recording(sampler)
    metrics = [iteration_step(learner, rec) for _ in range(iterations)]
    return learner, rec.batches, metrics


def assert_same_batches(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for f in dataclasses.fields(x):
            u, v = getattr(x, f.name), getattr(y, f.name)
            if isinstance(u, torch.Tensor):
                assert torch.equal(u, v), f.name
            else:
                np.testing.assert_array_equal(u, v, err_msg=f.name)


def assert_same_parameters(a, b):
    for (name, x), (_, y) in zip(a.policy.state_dict().items(), b.policy.state_dict().items(),
                                 strict=True):
        assert torch.equal(x, y), name
    for (name, x), (_, y) in zip(a.baseline.state_dict().items(),
                                 b.baseline.state_dict().items(), strict=True):
        assert torch.equal(x, y), name
    for name in ("mean", "var", "count"):
        assert torch.equal(getattr(a.normalizer, name), getattr(b.normalizer, name)), name


# --- per-episode seeds, no Ray ------------------------------------------------

def test_split_covers_every_episode_once():
    seeds = EpisodeSeeds(7, 3, 0, 10)
    for w in (1, 2, 3, 4, 10, 12):
        shares = seeds.split(w)
        assert [e for s in shares for e in range(s.start, s.stop)] == list(range(10))
        assert max(s.n for s in shares) - min(s.n for s in shares) <= 1


def test_a_share_draws_the_same_episodes_as_the_whole_batch():
    task = registry.make("pendulum-swingup")
    whole, part = EpisodeSeeds(5, 2, 0, 6), EpisodeSeeds(5, 2, 2, 5)
    a, b = whole.initial_states(task), part.initial_states(task)
    np.testing.assert_array_equal(b.qpos, a.qpos[2:5])
    np.testing.assert_array_equal(b.qvel, a.qvel[2:5])
    np.testing.assert_array_equal(b.sensordata, a.sensordata[2:5])
    np.testing.assert_array_equal(part.noise(H, 1), whole.noise(H, 1)[:, 2:5])
    other = EpisodeSeeds(5, 3, 0, 6).initial_states(task)  # the next iteration differs
    assert not np.array_equal(other.qpos, a.qpos)


@pytest.mark.parametrize("options,policy", [([], "mlp"), (["randomize.mass=0.3"], "mlp"),
                                            ([], "gru"), ([], "time-varying")])
def test_local_shares_concatenate_to_the_whole_batch(options, policy):
    learner = build(cfg(task_options=options, policy=policy))
    task, seeds = learner.task, EpisodeSeeds(0, 0, 0, N)
    whole = LocalSampler(task, N, threads=1)
    parts = [LocalSampler(task, s.n, threads=1) for s in seeds.split(2)]
    try:
        full = whole.sample(learner.policy, learner.normalizer, seeds, H)
        joined = concat([p.sample(learner.policy, learner.normalizer, s, H)
                         for p, s in zip(parts, seeds.split(2), strict=True)])
    finally:
        for s in (whole, *parts):
            s.close()
    assert_same_batches([full], [joined])
    if options:  # per-episode models, each from its episode's seed
        masses = [m.body_mass.sum() for m in seeds.initial_states(task).models]
        assert len(set(masses)) == N


# --- Ray ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ray_session():
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    yield ray
    if started:
        ray.shutdown()


@pytest.fixture(scope="module")
def local_run():
    learner = build(cfg())
    sampler = LocalSampler(learner.task, N, threads=1)
    try:
        return run(sampler)
    finally:
        sampler.close()


# Each actor holds one of the 2 CPUs, so at most 2 are alive at once: the tests
# below run in this order, each closing its actors before the next starts.

def test_train_with_the_ray_backend_matches_local(ray_session, tmp_path):
    """Through `train()`: config.backend picks the sampler; it uses the running Ray."""
    local = train(cfg(), tmp_path / "local", progress=False)
    distributed = train(cfg(backend="ray", workers=2), tmp_path / "ray", progress=False)
    assert [m["cost_mean"] for m in distributed.metrics] == \
        [m["cost_mean"] for m in local.metrics]
    assert all(m["workers"] == 2 for m in distributed.metrics)
    assert_same_parameters(local.learner, distributed.learner)
    assert distributed.eval_cost_mean == local.eval_cost_mean


def test_a_local_run_resumed_on_ray_matches_an_uninterrupted_one(ray_session, tmp_path):
    whole = train(cfg(iterations=4), tmp_path / "whole", progress=False)
    train(cfg(iterations=2), tmp_path / "split", progress=False)
    resumed = resume(tmp_path / "split", {"iterations": 4, "backend": "ray", "workers": 1},
                     progress=False)
    assert [m["cost_mean"] for m in resumed.metrics] == [m["cost_mean"] for m in whole.metrics]
    assert resumed.metrics[-1]["workers"] == 1
    assert_same_parameters(whole.learner, resumed.learner)


def ray_sampler(workers):
    learner = build(cfg())
    return RaySampler(learner.task, N, learner.policy, learner.normalizer, workers=workers)


def test_ray_with_one_worker_gives_the_local_trajectories_and_parameters(ray_session,
                                                                          local_run):
    sampler = ray_sampler(1)
    try:
        learner, batches, metrics = run(sampler)
    finally:
        sampler.close()
    assert all(m["workers"] == 1 for m in metrics)
    local_learner, local_batches, local_metrics = local_run
    assert_same_batches(local_batches, batches)
    assert_same_parameters(local_learner, learner)


def test_slots_on_ray_with_one_and_two_workers_give_the_local_episodes(ray_session):
    learner = build(TrainConfig(task="hopper", batch_episodes=8, horizon=30, threads=1))
    assert learner.sampling == "slots"
    seeds = SlotSeeds(0, 2, 0, 8)
    local = LocalSampler(learner.task, 8, threads=1)
    try:
        want = local.sample(learner.policy, learner.normalizer, seeds, 30)
    finally:
        local.close()
    assert want.n > 8 and want.cut.any()  # episodes were replaced; the last ones cut
    for workers in (1, 2):
        sampler = RaySampler(learner.task, 8, learner.policy, learner.normalizer,
                             workers=workers)
        try:
            got = sampler.sample(learner.policy, learner.normalizer, seeds, 30)
        finally:
            sampler.close()
        assert sampler.last["workers"] == workers
        assert_same_batches([want], [got])


@pytest.fixture(scope="module")
def two_workers(ray_session):
    """A RaySampler with 2 actors, reused: each iteration sends fresh weights."""
    sampler = ray_sampler(2)
    yield sampler
    sampler.close()


def test_ray_with_two_workers_gives_the_local_trajectories_and_parameters(two_workers,
                                                                           local_run):
    learner, batches, metrics = run(two_workers)
    assert all(m["workers"] == 2 and m["worker_restarts"] == 0 for m in metrics)
    local_learner, local_batches, local_metrics = local_run
    assert_same_batches(local_batches, batches)
    assert_same_parameters(local_learner, learner)
    assert [m["cost_mean"] for m in metrics] == [m["cost_mean"] for m in local_metrics]


def test_more_workers_than_cpus_is_a_config_error(ray_session):
    learner = build(cfg())
    with pytest.raises(ConfigError, match="workers = 3 is more than the 2 CPUs"):
        RaySampler(learner.task, N, learner.policy, learner.normalizer, workers=3)


def test_a_killed_worker_is_replaced_and_its_share_resampled(two_workers, local_run):
    sampler = two_workers
    killed = []

    def kill_first_actor_once(s):
        if not killed:
            killed.append(s.actors[0])
            ray.kill(s.actors[0])

    sampler.on_dispatch = kill_first_actor_once
    restarts_before = sampler.restarts
    try:
        learner, batches, metrics = run(sampler)
    finally:
        sampler.on_dispatch = None
    assert len(killed) == 1 and sampler.actors[0] is not killed[0]
    assert sampler.restarts == restarts_before + 1
    assert metrics[0]["worker_restarts"] == 1 and metrics[1]["worker_restarts"] == 0
    local_learner, local_batches, _ = local_run
    assert_same_batches(local_batches, batches)
    assert_same_parameters(local_learner, learner)


# --- the command line -------------------------------------------------------------

def test_cli_ray_mistakes_are_one_line_errors(run_mjrl):
    proc = run_mjrl("train", "pendulum-swingup", "--address", "127.0.0.1:1", "--iterations", "1")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "mjrl: error: address = '127.0.0.1:1' is invalid: a Ray address needs --backend ray"]
    proc = run_mjrl("train", "pendulum-swingup", "--backend", "ray", "--address", "127.0.0.1:1",
                    "--iterations", "1", "--no-progress")
    assert proc.returncode == 2, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("mjrl: error: no Ray cluster answers at address '127.0.0.1:1'"), \
        proc.stderr
