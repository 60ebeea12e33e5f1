"""Sampling with every slot busy (`mjrl.slots`): the packed trajectories, masks,
cut episodes and their bootstrap, the seeds of each slot's episodes."""

import dataclasses

import numpy as np
import pytest
import torch

from mjrl import registry
from mjrl.config import TrainConfig
from mjrl.errors import ConfigError
from mjrl.estimators import cost_to_go, gae, psi
from mjrl.learner import build, iteration_step
from mjrl.normalizer import ObsNormalizer
from mjrl.policies import GaussianMLP, make_policy
from mjrl.reinforce import surrogate
from mjrl.samplers import LocalSampler
from mjrl.seeding import SlotNoise, SlotSeeds, episode_start
from mjrl.sim import BatchSim
from mjrl.slots import sample_slots

H = 40  # a random hopper falls within about 20 steps: two or three episodes per slot


@pytest.fixture(scope="module")
def hopper():
    return registry.make("hopper")


def policy_for(task, seed=0, cls=GaussianMLP):
    torch.manual_seed(seed)
    return cls(task.obs_dim, task.act_dim)


def normalizer_for(task):
    norm = ObsNormalizer(task.obs_dim)
    norm.update(np.random.default_rng(0).normal(size=(50, task.obs_dim)))
    return norm


def slots(task, policy, n, lanes=1, engine="rollout", seeds=None, horizon=H):
    sim = BatchSim(task, n, nthread=2 if lanes > 1 else 1, lanes=lanes, engine=engine)
    try:
        return sample_slots(policy, sim, normalizer_for(task),
                            seeds or SlotSeeds(3, 5, 0, n), horizon)
    finally:
        sim.close()


def columns(traj, keep):
    """The batch restricted to the columns ``keep`` (a bool mask over episodes)."""
    out = {}
    for f in dataclasses.fields(traj):
        v = getattr(traj, f.name)
        if v is None:
            out[f.name] = None
        elif f.name in ("terminated", "diverged", "final_obs", "cut", "slot"):
            out[f.name] = v[keep]
        else:
            out[f.name] = v[:, keep.numpy() if isinstance(v, np.ndarray) else keep]
    return type(traj)(**out)


def assert_same(a, b):
    for f in dataclasses.fields(a):
        u, v = getattr(a, f.name), getattr(b, f.name)
        if isinstance(u, torch.Tensor):
            assert torch.equal(u, v), f.name
        else:
            np.testing.assert_array_equal(u, v, err_msg=f.name)


def test_every_slot_runs_its_budget_in_consecutive_episodes(hopper):
    n = 6
    traj = slots(hopper, policy_for(hopper), n)
    length = traj.mask.sum(0).long()
    assert traj.horizon == H and traj.env_steps == n * H  # nothing diverged: S x T steps
    assert traj.slots == n and traj.n > n  # episodes ended and were replaced
    assert traj.slot.tolist() == sorted(traj.slot.tolist())  # columns in (slot, k) order
    for s in range(n):
        cols = torch.nonzero(traj.slot == s).flatten()
        assert int(length[cols].sum()) == H  # the slot's episodes fill its H steps
        # every episode but the last ended by termination; the last is cut by the budget
        assert traj.terminated[cols[:-1]].all() and not traj.cut[cols[:-1]].any()
        assert bool(traj.cut[cols[-1]]) != bool(traj.terminated[cols[-1]])
    # masks are prefixes; masked rows are zeros
    running = traj.mask.bool()
    assert torch.equal(running, torch.arange(H)[:, None] < length[None, :])
    assert not traj.obs[~running].any() and not traj.act[~running].any()
    assert not traj.cost[~running].any()
    # terminated, cut and reached-H are exclusive; nothing diverged
    assert not (traj.terminated & traj.cut).any() and not traj.diverged.any()
    assert (length[traj.cut] < H).all()


def test_each_episode_starts_from_its_own_seed(hopper):
    n = 4
    seeds = SlotSeeds(3, 5, 0, n)
    traj = slots(hopper, policy_for(hopper), n, seeds=seeds)
    ks = torch.cat([torch.arange(int((traj.slot == s).sum())) for s in range(n)])
    start, noise = seeds.episodes(hopper, traj.slot.tolist(), ks.tolist(), H)
    np.testing.assert_array_equal(traj.raw_obs[0].numpy(),
                                  hopper.observe(start).astype(np.float32))
    np.testing.assert_array_equal(traj.qpos[0], start.qpos)
    assert noise.shape == (traj.n, H, hopper.act_dim)
    # the end state of a terminated episode is terminal, a cut episode's is not
    length = traj.mask.sum(0).long().numpy()
    end_qpos = traj.qpos[length, np.arange(traj.n)]
    end = hopper.initial_batch(np.random.default_rng(0), traj.n)
    end = dataclasses.replace(end, qpos=end_qpos,
                              qvel=np.zeros_like(end.qvel))  # terminal reads qpos
    done = hopper.terminal(end)
    assert done[traj.terminated.numpy()].all() and not done[traj.cut.numpy()].any()


@pytest.mark.parametrize("engine", ["rollout", "batch"])
def test_a_slots_episodes_do_not_depend_on_the_slot_count_or_lanes(hopper, engine):
    policy = policy_for(hopper)
    s16 = slots(hopper, policy, 16, engine=engine, seeds=SlotSeeds(3, 5, 0, 16))
    s32 = slots(hopper, policy, 32, engine=engine, seeds=SlotSeeds(3, 5, 0, 32))
    assert_same(s16, columns(s32, s32.slot < 16))
    if engine == "rollout":  # lanes are blocks of 32 slots on the rollout engine
        two = slots(hopper, policy, 64, lanes=2, seeds=SlotSeeds(3, 5, 0, 64))
        three = slots(hopper, policy, 96, lanes=3, seeds=SlotSeeds(3, 5, 0, 96))
        assert_same(s32, columns(two, two.slot < 32))
        assert_same(two, columns(three, three.slot < 64))
        share = slots(hopper, policy, 32, seeds=SlotSeeds(3, 5, 32, 64))  # slots 32..63 alone
        assert_same(share, columns(three, (three.slot >= 32) & (three.slot < 64)))


def test_a_non_terminating_task_runs_one_episode_per_slot_to_h():
    task = registry.make("pendulum-swingup")
    traj = slots(task, policy_for(task), 4, horizon=25)
    assert traj.n == 4 and traj.mask.all() and not traj.cut.any()
    assert traj.finished.all() and not traj.terminated.any()


def test_a_diverged_episode_is_masked_and_its_slot_restarts_clean(hopper):
    class Blowup(GaussianMLP):  # NaN actions for slot 0 at its 4th control step
        calls = 0

        def _act(self, obs, steps, generator, deterministic, noise):
            a = super()._act(obs, steps, generator, deterministic, noise)
            Blowup.calls += 1
            if Blowup.calls == 4:
                a[0] = float("nan")
            return a

    traj = slots(hopper, policy_for(hopper, cls=Blowup), 3)
    first, second = torch.nonzero(traj.slot == 0).flatten()[:2]
    assert traj.diverged[first] and not traj.terminated[first]
    assert traj.mask[:, first].sum() == 3  # the diverged step is not the episode's
    assert not traj.diverged[second] and traj.mask[0, second] == 1
    assert traj.env_steps == 3 * H - 1 and traj.diverged.sum() == 1
    assert torch.isfinite(traj.cost).all() and torch.isfinite(traj.obs).all()


# --- the cut: truncation bootstrapped from the baseline -----------------------------

def test_cost_to_go_and_gae_owe_the_bootstrap_at_each_cut_column():
    # column 0 terminates at step 1 (L = 2), column 1 reaches H = 4, column 2 is cut
    # after 3 steps (L = 3) with V(o_3) = 5, column 3 is cut after 1 step with V = -2
    cost = torch.tensor([[1., 2., 3., 4.], [1., 2., 3., 0.], [0., 2., 3., 0.],
                         [0., 2., 0., 0.]])
    mask = torch.tensor([[1., 1., 1., 1.], [1., 1., 1., 0.], [0., 1., 1., 0.],
                         [0., 1., 0., 0.]])
    cost = cost * mask
    terminated = torch.tensor([True, False, False, False])
    cut = torch.tensor([False, False, True, True])
    bootstrap = torch.tensor([100., 100., 5., -2.])  # owed only by the cut columns
    g = 0.5
    ctg = cost_to_go(cost, mask, g, bootstrap, terminated, truncated=cut)
    expected = torch.tensor([
        [1 + g, 2 + 2 * g + 2 * g**2 + 2 * g**3, 3 + 3 * g + 3 * g**2 + 5 * g**3, 4 - 2 * g],
        [1, 2 + 2 * g + 2 * g**2, 3 + 3 * g + 5 * g**2, 0],
        [0, 2 + 2 * g, 3 + 5 * g, 0],
        [0, 2, 0, 0]]) * mask
    torch.testing.assert_close(ctg, expected)
    # GAE: V after the last running step of a cut column is its bootstrap; after a
    # termination and after H (not truncated here) it is 0
    values = torch.tensor([[0.5, 1., 2., 3.], [0.25, 1., 1., 0.], [0., 1., 1., 0.],
                           [0., 1., 0., 0.]]) * mask
    lam = 0.5
    adv = gae(cost, mask, values, g, lam, bootstrap, terminated, truncated=cut)
    v_next = torch.tensor([[0.25, 1., 1., -2.], [0., 1., 1., 0.], [0., 1., 5., 0.],
                           [0., 0., 0., 0.]])
    delta = (cost + g * v_next - values) * mask
    expected = torch.zeros_like(delta)
    running = torch.zeros(4)
    for h in reversed(range(4)):  # A_h = delta_h + g lam A_{h+1}; 0 after an episode
        running = delta[h] + g * lam * running
        expected[h] = running
    torch.testing.assert_close(adv, expected * mask)
    # lambda = 1 is the bootstrapped cost-to-go minus the values
    torch.testing.assert_close(gae(cost, mask, values, g, 1.0, bootstrap, terminated, cut),
                               (ctg - values) * mask)
    # through psi: the default (no truncated=) owes nothing before H
    plain = psi(cost, mask, g, "cost-to-go", bootstrap=bootstrap, terminated=terminated)
    torch.testing.assert_close(plain, cost_to_go(cost, mask, g, bootstrap, terminated))
    assert plain[0, 2] == 3 + 3 * g + 3 * g**2  # by default nothing is owed before H


def test_the_learner_bootstraps_cut_episodes_from_the_baseline(hopper, monkeypatch):
    learner = build(TrainConfig(task="hopper", batch_episodes=4, horizon=H, threads=1,
                                baseline_epochs=1))
    assert learner.sampling == "slots"
    sampler = LocalSampler(learner.task, 4, threads=1)
    seen = {}
    import mjrl.learner

    real = mjrl.learner.psi

    def spy(*args, **kw):
        seen.update(kw)
        return real(*args, **kw)

    monkeypatch.setattr(mjrl.learner, "psi", spy)
    try:
        iteration_step(learner, sampler)  # fits the baseline once
        traj = sampler.sample(learner.policy, learner.normalizer,
                              SlotSeeds(0, 1, 0, 4), H)  # what iteration 1 samples
        length = traj.mask.sum(0).long()
        x = torch.cat([traj.final_obs, (length.float() / H)[:, None]], 1)
        b = learner.baseline
        with torch.no_grad():  # V(o_L, L / H) before iteration 1 fits again
            expected = b.net(x).squeeze(-1) * b.target_std + b.target_mean
        iteration_step(learner, sampler)
    finally:
        sampler.close()
    cut = seen["truncated"]
    assert torch.equal(cut, traj.cut) and cut.any()
    torch.testing.assert_close(seen["bootstrap"], expected, rtol=0, atol=0)


def test_the_surrogate_is_a_mean_over_slots(hopper):
    policy = policy_for(hopper)
    traj = slots(hopper, policy, 4)
    weights = torch.randn(traj.cost.shape) * traj.mask
    logp = policy.log_prob(traj.obs, traj.act)
    expected = (weights * logp * traj.mask).sum() / 4
    torch.testing.assert_close(surrogate(policy, traj, weights), expected)


# --- when slots are used ---------------------------------------------------------

def test_auto_keeps_slots_busy_only_for_terminating_tasks():
    assert build(TrainConfig(task="hopper")).sampling == "slots"
    assert build(TrainConfig(task="half-cheetah")).sampling == "episodes"
    assert build(TrainConfig(task="hopper", sampling="episodes")).sampling == "episodes"
    assert build(TrainConfig(task="hopper", policy="gru")).sampling == "episodes"
    assert build(TrainConfig(task="hopper", task_options=["obs=positions"])).sampling == "slots"
    assert build(TrainConfig(task="pendulum-swingup", sampling="slots")).sampling == "slots"
    with pytest.raises(ConfigError, match="sampling = 'slots' is not possible"):
        build(TrainConfig(task="hopper", policy="gru", sampling="slots"))


def test_time_varying_and_open_loop_policies_act_at_each_slots_own_step(hopper):
    for kind in ("time-varying", "open-loop"):
        torch.manual_seed(0)
        policy = make_policy(kind, hopper.obs_dim, hopper.act_dim, H)
        traj = slots(hopper, policy, 3)
        mean, log_std = policy.distribution(traj.obs)  # time-major: row h is step h
        noise = (traj.act - mean) / torch.exp(log_std)
        running = traj.mask.bool()
        seeds = SlotSeeds(3, 5, 0, 3)
        ks = torch.cat([torch.arange(int((traj.slot == s).sum())) for s in range(3)])
        _, eps = seeds.episodes(hopper, traj.slot.tolist(), ks.tolist(), H)
        eps = torch.from_numpy(eps).transpose(0, 1)  # [H, N, act_dim]
        torch.testing.assert_close(noise[running], eps[running], rtol=1e-4, atol=1e-4)


def test_slot_noise_drawn_in_blocks_is_each_episodes_whole_draw(hopper):
    """`SlotNoise` draws an episode's noise a block at a time as its steps reach
    it; every row equals that of the episode's whole [H, act_dim] draw
    (`episode_start`), across block boundaries and restarts."""
    seeds, horizon, n = SlotSeeds(3, 5, 0, 3), 23, 3
    noise = SlotNoise(n, hopper.act_dim, horizon, block=4)
    state, rngs = seeds.starts(hopper, [0, 1, 2], [0, 0, 0])
    noise.start(range(n), rngs)
    whole = {s: episode_start(hopper, seeds.sequence(s, 0), horizon) for s in range(n)}
    for s in range(n):  # the same initial state as episode_start's
        np.testing.assert_array_equal(state.qpos[s], whole[s][0].qpos[0])
    k, h = np.zeros(n, int), np.zeros(n, int)
    lengths = {0: [23], 1: [5, 9, 23], 2: [4, 8, 1, 23]}  # slot 1 restarts mid-block
    for _ in range(horizon):
        rows = noise.at(h)
        for s in range(n):
            np.testing.assert_array_equal(rows[s], whole[s][1][h[s]])
        h += 1
        for s in range(n):
            if h[s] == lengths[s][k[s]] and h[s] < horizon:
                k[s] += 1
                h[s] = 0
                _, (rng,) = seeds.starts(hopper, [s], [int(k[s])])
                noise.start([s], [rng])
                whole[s] = episode_start(hopper, seeds.sequence(s, int(k[s])), horizon)
        if (h >= horizon).any():
            break


@pytest.mark.parametrize("engine", ["rollout", "batch"])
def test_a_restarted_episode_carries_its_data_fields(engine):
    """Ant's observation and cost read MjData fields (cfrc_ext, xpos): an episode
    started in a slot mid-batch sees the same numbers as when run alone."""
    task = registry.make("ant")
    assert task.data_fields and task.terminates
    policy = policy_for(task)
    with torch.no_grad():  # wild actions: the ant flips and its episodes end early
        policy.log_std_param.fill_(1.5)
    n, horizon = 4, 60
    seeds = SlotSeeds(3, 5, 0, n)
    traj = slots(task, policy, n, engine=engine, seeds=seeds, horizon=horizon)
    later = torch.nonzero(torch.cat([torch.arange(int((traj.slot == s).sum()))
                                     for s in range(n)]) > 0).flatten()
    assert len(later), "no slot restarted an episode"
    for col in later[:3].tolist():
        s = int(traj.slot[col])
        k = int(col - torch.nonzero(traj.slot == s).flatten()[0])
        start, _ = seeds.episodes(task, [s], [k], horizon)
        sim = BatchSim(task, 1, nthread=1, engine=engine)
        try:
            state = sim.set_state(start)
            length = int(traj.mask[:, col].sum())
            for h in range(length):
                o = task.observe(state)
                np.testing.assert_array_equal(o.astype(np.float32), traj.raw_obs[h, col:col + 1])
                a = traj.act[h, col:col + 1].double().numpy()
                nxt = sim.step(a)
                c = task.transition_cost(state, a, nxt)
                np.testing.assert_array_equal(np.float32(c), traj.cost[h, col:col + 1])
                state = nxt
        finally:
            sim.close()
