"""mjrl.load_policy: a checkpoint's policy acting on raw observations."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import mjrl
from mjrl import checkpoint
from mjrl.config import TrainConfig
from mjrl.errors import CheckpointError
from mjrl.learner import build, evaluate
from mjrl.model import forward_states
from mjrl.rollout import sample
from mjrl.sim import BatchSim


def trained_checkpoint(path, seed: int = 0, **config):
    """A checkpoint whose policy acts far from its initial near-zero mean, with
    observation statistics that are not the identity: every weight redrawn, the
    normalizer fed the observations of a sampled batch. Returns the checkpoint file."""
    learner = build(TrainConfig(**config))
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in learner.policy.named_parameters():
            scale = 0.1 if "log_std" in name else 0.6
            p.copy_(scale * torch.randn(p.shape, generator=gen) + (-0.7 if "log_std" in name
                                                                   else 0.0))
    traj = evaluate(learner, 4, seed=seed + 1, deterministic=False)
    learner.normalizer.update(traj.raw_obs[traj.mask.bool()].numpy())
    file = path / "checkpoint.pt"
    checkpoint.save(file, learner.state_dict())
    return file


def gym_episode(policy, env_id: str, seed: int) -> tuple[float, int]:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    policy.reset()
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy.act(obs))
        total, steps, done = total + reward, steps + 1, terminated or truncated
    env.close()
    return total, steps


def test_returns_in_genuine_halfcheetah_equal_the_mirror_on_the_exact_engine(tmp_path):
    """The loaded policy in gymnasium's HalfCheetah-v5 and mjrl's sampler on the batch
    engine, from gymnasium's reset states for the same seeds, get the same returns."""
    file = trained_checkpoint(tmp_path, task="half-cheetah", hidden=[32, 32])
    policy = mjrl.load_policy(tmp_path)  # the run directory
    assert (policy.task, policy.obs_dim, policy.act_dim) == ("half-cheetah", 17, 6)
    seeds = [0, 1, 2]
    genuine = [gym_episode(policy, "HalfCheetah-v5", s) for s in seeds]
    exported = [gym_episode(mjrl.load_policy(file), "mjrl/half-cheetah-v0", s) for s in seeds]
    assert [n for _, n in genuine] == [1000] * 3
    np.testing.assert_allclose([r for r, _ in exported], [r for r, _ in genuine], rtol=1e-12)
    # mjrl's own sampler from gymnasium's reset states, one episode per simulator (in
    # a batch the policy's matrix products may round a row differently: chaos then
    # takes the episodes apart)
    task, sampled = mjrl.make("half-cheetah"), []
    for s in seeds:
        u = gym.make("HalfCheetah-v5").unwrapped
        u.reset(seed=s)
        state = forward_states(task.model, u.data.qpos[None], u.data.qvel[None], step=0)
        sim = BatchSim(task, 1, nthread=1, engine="batch")
        traj = sample(policy.policy, sim, policy.normalizer, start=state, deterministic=True)
        sim.close()
        sampled.append(-float(traj.cost.double().sum()))  # costs are stored as float32
    np.testing.assert_allclose(sampled, [r for r, _ in genuine], rtol=1e-5)
    assert np.ptp([r for r, _ in genuine]) > 1.0  # the seeds give different episodes


def drive(policy, task, start, horizon: int) -> np.ndarray:
    """Actions ``[H, N, act_dim]`` of ``policy.act`` closing the loop on a simulator."""
    sim = BatchSim(task, start.n, nthread=1)
    state, out = sim.set_state(start), []
    policy.reset()
    for _ in range(horizon):
        out.append(policy.act(task.observe(state)))
        state = sim.step(out[-1])
    sim.close()
    return np.array(out)


@pytest.mark.parametrize("kind", ["mlp", "linear", "time-varying", "open-loop", "gru", "lstm"])
def test_raw_observations_give_the_samplers_actions(tmp_path, kind):
    """Acting on the task's raw observations, the loaded policy reproduces a
    deterministic rollout of training's sampler: bit for bit for the whole batch, to
    float32 rounding for one episode alone (a matrix product may round a row
    differently in a larger one); reset() starts the memory and the step index afresh."""
    trained_checkpoint(tmp_path, task="pendulum-swingup", policy=kind, horizon=30,
                       hidden=[16], rnn_size=8)
    policy = mjrl.load_policy(tmp_path / "checkpoint.pt")
    task = mjrl.make("pendulum-swingup")
    start = task.initial_batch(np.random.default_rng(4), 5)
    sim = BatchSim(task, 5, nthread=1)
    traj = sample(policy.policy, sim, policy.normalizer, start=start, deterministic=True,
                  horizon=30)
    sim.close()
    act = traj.act.numpy().astype(np.float64)
    np.testing.assert_array_equal(drive(policy, task, start, 30), act)
    np.testing.assert_array_equal(drive(policy, task, start, 30), act)  # after reset()
    one = forward_states(task.model, start.qpos[2:3], start.qvel[2:3], step=0)
    np.testing.assert_allclose(drive(policy, task, one, 30)[:, 0], act[:, 2], rtol=0,
                               atol=1e-5)
    assert policy.sequential == (kind not in ("mlp", "linear"))
    assert np.ptp(act) > 0.5  # the policy acts, far from its initial near-zero mean


def test_sampled_actions_follow_the_gaussian_and_the_generator(tmp_path):
    trained_checkpoint(tmp_path, task="reacher", hidden=[16])
    policy = mjrl.load_policy(tmp_path)
    obs = np.linspace(-1, 1, policy.obs_dim)
    mean = policy.act(obs)
    a = policy.act(obs, deterministic=False, generator=torch.Generator().manual_seed(3))
    b = policy.act(obs, deterministic=False, generator=torch.Generator().manual_seed(3))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, mean)
    samples = policy.act(np.tile(obs, (4000, 1)), deterministic=False,
                         generator=torch.Generator().manual_seed(4))
    sigma = np.exp(policy.policy.log_std.detach().numpy())
    np.testing.assert_allclose(samples.mean(0), mean, atol=4 * sigma.max() / np.sqrt(4000))
    np.testing.assert_allclose(samples.std(0), sigma, rtol=0.05)


def test_mistakes_are_one_line_errors(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        mjrl.load_policy(tmp_path / "missing")
    trained_checkpoint(tmp_path, task="pendulum-swingup", policy="gru", rnn_size=4)
    policy = mjrl.load_policy(tmp_path)
    with pytest.raises(ValueError, match="size 3"):
        policy.act(np.zeros(4))
    policy.act(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="reset"):
        policy.act(np.zeros((3, 3)))
    policy.reset()
    assert policy.act(np.zeros((3, 3))).shape == (3, 1)
    payload = checkpoint.load(tmp_path)
    payload["policy"] = {k: v[:1] for k, v in payload["policy"].items()}
    checkpoint.save(tmp_path / "bad.pt", payload)
    with pytest.raises(CheckpointError, match="does not fit"):
        mjrl.load_policy(tmp_path / "bad.pt")
