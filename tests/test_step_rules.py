"""Step-size schedules and the natural policy gradient (mjrl.reinforce)."""

import math

import numpy as np
import pytest
import torch

from mjrl.config import TrainConfig
from mjrl.errors import ConfigError
from mjrl.estimators import normalize, psi
from mjrl.learner import build
from mjrl.policies import GaussianMLP, make_policy
from mjrl.reinforce import (
    FISHER_MIN_ROWS,
    conjugate_gradient,
    fisher_rows,
    fisher_vector_product,
    make_optimizer,
    mean_kl,
    npg_update,
    step_size_factor,
    surrogate,
)
from mjrl.rollout import sample
from mjrl.seeding import fisher_rng
from mjrl.sim import make_sim
from mjrl.train import resume, train

# --- schedules -------------------------------------------------------------------------


def test_schedule_factors():
    assert [step_size_factor("constant", i, 4) for i in range(4)] == [1.0] * 4
    assert [step_size_factor("linear", i, 4) for i in range(4)] == [1.0, 0.75, 0.5, 0.25]
    cos = [step_size_factor("cosine", i, 4) for i in range(5)]
    assert cos[0] == 1.0 and math.isclose(cos[2], 0.5) and cos[4] == 0.0
    assert math.isclose(cos[1], (1 + math.cos(math.pi / 4)) / 2)
    assert all(a > b for a, b in zip(cos, cos[1:], strict=False))
    with pytest.raises(ValueError):
        step_size_factor("exponential", 0, 4)


def small(**kw) -> TrainConfig:
    base = dict(task="pendulum-swingup", iterations=4, batch_episodes=8, horizon=40, threads=1,
                eval_episodes=2, record_episodes=0, gae_lambda=0.95)
    return TrainConfig(**{**base, **kw})


def test_linear_schedule_sets_the_adam_learning_rate_each_iteration(tmp_path):
    result = train(small(lr=0.01, lr_schedule="linear"), tmp_path / "run", progress=False)
    assert [m["step_size"] for m in result.metrics] == pytest.approx([0.01, 0.0075, 0.005,
                                                                      0.0025])
    # the optimizer really stepped with the last scheduled rate
    assert result.learner.optimizer.param_groups[0]["lr"] == pytest.approx(0.0025)


def test_log_std_lr_gives_the_log_std_its_own_scheduled_rate(tmp_path):
    result = train(small(lr=0.01, log_std_lr=0.05, lr_schedule="linear", iterations=2),
                   tmp_path / "run", progress=False)
    learner = result.learner
    trunk, log_std = learner.optimizer.param_groups
    assert [p is learner.policy.log_std_param for p in log_std["params"]] == [True]
    assert not any(p is learner.policy.log_std_param for p in trunk["params"])
    # the schedule scales both groups: the last update ran at 1/2 of each rate
    assert (trunk["lr"], log_std["lr"]) == pytest.approx((0.005, 0.025))
    # Adam's first step moves every parameter by its learning rate (sign of the gradient)
    policy = GaussianMLP(3, 1, hidden=(8,), init_log_std=-0.5)
    opt = make_optimizer("adam", policy.parameters(), 0.01, log_std_params=[policy.log_std_param],
                         log_std_lr=0.2)
    before = [p.detach().clone() for p in policy.parameters()]
    policy.log_prob(torch.randn(32, 3), torch.randn(32, 1)).sum().neg().backward()
    opt.step()
    moved = {n: (p.detach() - b).abs().max().item()
             for (n, p), b in zip(policy.named_parameters(), before, strict=True)}
    assert moved.pop("log_std_param") == pytest.approx(0.2, rel=1e-4)
    assert max(moved.values()) == pytest.approx(0.01, rel=1e-3)
    for bad in (dict(log_std_lr=-1.0), dict(log_std_lr=0.1, optimizer="npg"),
                dict(log_std_lr=0.1, state_dependent_std=True)):
        with pytest.raises(ConfigError, match="log_std_lr"):
            small(**bad).validate()


def test_a_step_budget_stops_the_run_and_carries_the_schedule(tmp_path):
    # 8 episodes x 40 steps = 320 steps per iteration; a budget of 700 needs 3
    result = train(small(lr=0.01, lr_schedule="linear", iterations=50, max_env_steps=700),
                   tmp_path / "run", progress=False)
    assert [m["env_steps"] for m in result.metrics] == [320, 640, 960]
    # the schedule runs over the budget: 1 - steps before the update / 700
    assert [m["step_size"] for m in result.metrics] == pytest.approx(
        [0.01, 0.01 * (1 - 320 / 700), 0.01 * (1 - 640 / 700)])
    with pytest.raises(ConfigError, match="max_env_steps"):
        small(max_env_steps=-1).validate()


def test_a_step_budget_gives_terminating_tasks_their_steps(tmp_path):
    # hopper episodes of a random policy fall within about 20-100 steps
    result = train(TrainConfig(task="hopper", iterations=1000, batch_episodes=4, threads=1,
                               max_env_steps=1500, eval_episodes=1, record_episodes=0,
                               sampling="episodes"),
                   tmp_path / "run", progress=False)
    m = result.metrics
    assert m[-1]["terminated"] > 0 and m[-1]["episode_length"] < 1000
    assert m[-1]["env_steps"] >= 1500 > m[-2]["env_steps"]


def test_slots_give_terminating_tasks_a_full_batch_every_iteration(tmp_path):
    # the default for a task that terminates: S slots x H steps each iteration
    result = train(TrainConfig(task="hopper", iterations=1000, batch_episodes=4, threads=1,
                               horizon=100, max_env_steps=1000, eval_episodes=1,
                               record_episodes=0), tmp_path / "run", progress=False)
    m = result.metrics
    assert [r["env_steps_iter"] for r in m] == [400, 400, 400]
    assert all(r["episodes"] > 4 and r["terminated"] > 0 for r in m)
    assert all(r["episode_length"] < 100 for r in m)


def test_schedule_changes_the_run(tmp_path):
    a = train(small(lr=0.01), tmp_path / "a", progress=False)
    b = train(small(lr=0.01, lr_schedule="cosine"), tmp_path / "b", progress=False)
    # iteration 1 has factor 1 in both; later updates differ
    assert a.metrics[1]["cost_mean"] == b.metrics[1]["cost_mean"]
    pa = torch.nn.utils.parameters_to_vector(a.learner.policy.parameters())
    pb = torch.nn.utils.parameters_to_vector(b.learner.policy.parameters())
    assert not torch.equal(pa, pb)


def test_schedule_config_is_validated_and_resume_keeps_its_length(tmp_path):
    with pytest.raises(ConfigError, match="lr_schedule"):
        small(lr_schedule="step").validate()
    with pytest.raises(ConfigError, match="npg_delta"):
        small(optimizer="npg", npg_delta=0.0).validate()
    with pytest.raises(ConfigError, match="max_grad_norm"):
        small(optimizer="npg", max_grad_norm=1.0).validate()
    train(small(iterations=2, lr_schedule="linear"), tmp_path / "run", progress=False)
    with pytest.raises(ConfigError, match="lr_schedule 'linear' spreads"):
        resume(tmp_path / "run", {"iterations": 4}, progress=False)


# --- the natural gradient --------------------------------------------------------------

def tiny_policy() -> GaussianMLP:
    torch.manual_seed(0)
    policy = GaussianMLP(3, 2, hidden=(4,), init_log_std=-0.3).double()
    with torch.no_grad():  # a mean layer far from its near-zero init: a generic Fisher
        policy.mean_layer.weight.normal_(0.0, 0.5)
        policy.log_std_param.copy_(torch.tensor([-0.3, 0.2]))
    return policy


def explicit_fisher(policy, obs, mask) -> torch.Tensor:
    """F = mean over unmasked samples of J^T diag(1/sigma^2, 2) J, J = d(mu, log sigma)/dtheta.

    The Fisher information of a diagonal Gaussian in its (mu, log sigma)
    coordinates is diag(1/sigma^2, 2); J is built column by column by autograd.
    """
    names = [n for n, _ in policy.named_parameters()]
    params = [p.detach() for p in policy.parameters()]
    sizes = [p.numel() for p in params]
    theta0 = torch.cat([p.reshape(-1) for p in params])
    F = torch.zeros(len(theta0), len(theta0), dtype=torch.float64)
    for o, m in zip(obs.reshape(-1, obs.shape[-1]), mask.reshape(-1), strict=True):
        if m == 0:
            continue

        def mu_log_std(theta, o=o):
            named = {n: c.view_as(p) for n, c, p in zip(names, torch.split(theta, sizes),
                                                        params, strict=True)}
            mean = torch.func.functional_call(policy, named, (o[None],))[0]  # forward = mu
            log_std = named["log_std_param"].clamp(policy.min_log_std, policy.max_log_std)
            return torch.cat([mean, log_std])

        J = torch.autograd.functional.jacobian(mu_log_std, theta0)  # [2 act_dim, P]
        log_std = policy.log_std.detach()
        w = torch.cat([torch.exp(-2 * log_std), torch.full_like(log_std, 2.0)])
        F += J.T @ (w[:, None] * J)
    return F / mask.sum()


def batch(policy, H=5, N=6, seed=1):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(H, N, 3, generator=g, dtype=torch.float64)
    act = torch.randn(H, N, 2, generator=g, dtype=torch.float64)
    mask = torch.ones(H, N, dtype=torch.float64)
    mask[3:, 0] = 0  # an episode that terminated
    adv = torch.randn(H, N, generator=g, dtype=torch.float64)
    return obs, act, mask, adv


def test_fisher_vector_product_is_the_explicit_fisher():
    policy = tiny_policy()
    obs, _, mask, _ = batch(policy)
    F = explicit_fisher(policy, obs, mask)
    fvp = fisher_vector_product(policy, obs, mask, damping=0.1)
    P = F.shape[0]
    V = torch.randn(P, 4, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    for v in V.T:
        torch.testing.assert_close(fvp(v), F @ v + 0.1 * v, rtol=1e-9, atol=1e-12)
    # the Fisher of the notes' scores: E_a[g g^T] at one observation, by sampling actions
    o = obs[:1, :1]
    F1 = explicit_fisher(policy, o, torch.ones(1, 1, dtype=torch.float64))
    n = 40000
    mean, log_std = policy.distribution(o.expand(1, n, 3))
    a = (mean + torch.exp(log_std) * torch.randn(mean.shape, dtype=torch.float64,
                                                 generator=torch.Generator().manual_seed(3)))
    scores = policy.score(o.expand(1, n, 3), a.detach())
    flat = torch.cat([scores[name].reshape(n, -1) for name, _ in policy.named_parameters()], 1)
    F_mc = flat.T @ flat / n
    assert torch.linalg.matrix_norm(F_mc - F1) < 0.05 * torch.linalg.matrix_norm(F1)


@pytest.mark.parametrize("kind", ["mlp", "linear", "time-varying"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_closed_form_fisher_product_is_the_double_backward_one(kind, dtype):
    torch.manual_seed(0)
    H, N, obs_dim = 30, 5, 4
    policy = make_policy(kind, obs_dim, 2, H, hidden=(8, 8), activation="tanh").to(dtype)
    with torch.no_grad():  # away from the init: a generic mean and sigma, one log sigma
        for p in policy.parameters():  # held by its clamp (its Fisher entries are 0)
            p.add_(0.3 * torch.randn_like(p))
        policy.log_std_param[1] = policy.max_log_std + 0.5
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(H, N, obs_dim, generator=g, dtype=dtype).reshape(-1, obs_dim)
    steps = torch.arange(H).view(H, 1).expand(H, N).reshape(-1)
    exact = fisher_vector_product(policy, obs, torch.ones(len(obs), dtype=dtype), 0.0, steps)
    closed = policy.gauss_newton_fisher(obs, steps)
    P = sum(p.numel() for p in policy.parameters())
    tol = 1e-6 if dtype == torch.float32 else 1e-12
    for _ in range(4):
        v = torch.randn(P, generator=g, dtype=dtype)
        a, b = exact(v), closed(v)
        assert float(torch.linalg.vector_norm(a - b) / torch.linalg.vector_norm(a)) < tol
    # a state-dependent sigma has no closed form: the update takes double backward
    sd = make_policy(kind, obs_dim, 2, H, hidden=(8,), state_dependent_std=True)
    assert sd.gauss_newton_fisher(obs.float(), steps) is None


def test_npg_uses_the_unmasked_rows_and_the_closed_form():
    cfg = small(optimizer="npg", npg_delta=0.02, batch_episodes=16, horizon=60)
    learner, traj = pendulum_batch(cfg)
    traj.mask[40:, :5] = 0  # episodes that ended early: their rows must not count
    w = psi(traj.cost, traj.mask, 0.99, baseline=learner.baseline.predict(traj)) * traj.mask
    policy = learner.policy
    params = [p for p in policy.parameters() if p.requires_grad]
    theta = torch.nn.utils.parameters_to_vector(params).detach().clone()
    stats = npg_update(policy, learner.optimizer, traj, w)
    step = torch.nn.utils.parameters_to_vector(params).detach() - theta
    torch.nn.utils.vector_to_parameters(theta, params)
    # today's product over the padded batch with the mask: the same step
    g = torch.cat([t.reshape(-1) for t in torch.autograd.grad(
        surrogate(policy, traj, w), params)])
    fvp = fisher_vector_product(policy, traj.obs, traj.mask, learner.optimizer.damping)
    x = conjugate_gradient(fvp, g, learner.optimizer.cg_iters)
    expected = -math.sqrt(2 * learner.optimizer.delta / float(g @ x)) * x
    # (float32 rounding, amplified by 10 CG iterations, is all that differs)
    assert float(torch.nn.functional.cosine_similarity(step, expected, 0)) > 0.99999
    assert float(torch.linalg.vector_norm(step - expected)
                 / torch.linalg.vector_norm(expected)) < 0.01
    assert stats["kl"] == pytest.approx(0.02, rel=0.2)


def test_the_fisher_rows_are_a_share_drawn_per_seed_and_iteration():
    n = 32000
    a = fisher_rows(n, 0.2, fisher_rng(7, 3))
    assert len(a) == 6400 and len(set(a.tolist())) == 6400 and (np.diff(a) > 0).all()
    np.testing.assert_array_equal(a, fisher_rows(n, 0.2, fisher_rng(7, 3)))
    assert not np.array_equal(a, fisher_rows(n, 0.2, fisher_rng(7, 4)))  # next iteration
    assert not np.array_equal(a, fisher_rows(n, 0.2, fisher_rng(8, 3)))  # another seed
    assert len(fisher_rows(10000, 0.2, fisher_rng(7, 3))) == FISHER_MIN_ROWS  # the floor
    assert fisher_rows(3000, 0.2, fisher_rng(7, 3)) is None  # fewer rows: all of them
    assert fisher_rows(n, 1.0, fisher_rng(7, 3)) is None
    assert fisher_rows(n, 0.2, None) is None


def test_a_run_with_a_fisher_share_resumes_bit_for_bit(tmp_path):
    kw = dict(optimizer="npg", npg_fisher_fraction=0.01, batch_episodes=8, horizon=600)
    whole = train(small(iterations=4, **kw), tmp_path / "whole", progress=False)
    assert all(m["env_steps_iter"] > FISHER_MIN_ROWS for m in whole.metrics)  # a share
    train(small(iterations=2, **kw), tmp_path / "split", progress=False)
    resumed = resume(tmp_path / "split", {"iterations": 4}, progress=False)
    assert [m["kl"] for m in resumed.metrics] == [m["kl"] for m in whole.metrics]
    for a, b in zip(whole.learner.policy.parameters(), resumed.learner.policy.parameters(),
                    strict=True):
        assert torch.equal(a, b)


def test_conjugate_gradient_solves_with_the_explicit_fisher_inverse():
    policy = tiny_policy()
    obs, act, mask, adv = batch(policy)
    F = explicit_fisher(policy, obs, mask)
    params = list(policy.parameters())

    class Traj:
        pass

    traj = Traj()
    traj.obs, traj.act, traj.mask = obs, act, mask
    g = torch.cat([t.reshape(-1) for t in torch.autograd.grad(
        surrogate(policy, traj, adv), params)])
    damping = 1e-3
    exact = torch.linalg.solve(F + damping * torch.eye(len(g), dtype=torch.float64), g)
    fvp = fisher_vector_product(policy, obs, mask, damping)
    x = conjugate_gradient(fvp, g, iters=3 * len(g), tol=1e-28)
    torch.testing.assert_close(x, exact, rtol=1e-6, atol=1e-9)
    # a few iterations are a partial solve, not the answer
    x3 = conjugate_gradient(fvp, g, iters=3)
    assert torch.linalg.vector_norm(x3 - exact) > 1e-3 * torch.linalg.vector_norm(exact)


def pendulum_batch(cfg):
    learner = build(cfg)
    sim = make_sim(learner.task, cfg.batch_episodes, nthread=1)
    try:
        traj = sample(learner.policy, sim, learner.normalizer, np.random.default_rng(0),
                      torch.Generator().manual_seed(0), horizon=cfg.horizon)
    finally:
        sim.close()
    return learner, traj


@pytest.mark.parametrize("delta", [0.003, 0.02])
def test_npg_step_moves_the_policy_by_kl_delta(delta):
    cfg = small(optimizer="npg", npg_delta=delta, batch_episodes=16, horizon=60)
    learner, traj = pendulum_batch(cfg)
    w = normalize(psi(traj.cost, traj.mask, 0.99, baseline=learner.baseline.predict(traj),
                      gae_lambda=0.95), traj.mask)
    before = [p.detach().clone() for p in learner.policy.parameters()]
    with torch.no_grad():
        old_mean, old_log_std = learner.policy.distribution(traj.obs)
    stats = npg_update(learner.policy, learner.optimizer, traj, w)
    assert not stats["skipped"]
    with torch.no_grad():
        kl = float(mean_kl(learner.policy, traj.obs, traj.mask, old_mean, old_log_std))
    assert kl == pytest.approx(stats["kl"])
    assert kl == pytest.approx(delta, rel=0.15)
    assert any(not torch.equal(a, b) for a, b in zip(before, learner.policy.parameters(),
                                                     strict=True))
    # the step lowers the surrogate (cost is minimized): first-order decrease ~ -sqrt(2 delta g^T x)
    assert surrogate(learner.policy, traj, w).item() < stats["loss"]


def test_npg_trains_with_the_value_baseline_gae_and_a_schedule(tmp_path):
    # (more samples than policy parameters, so the Fisher is well determined)
    cfg = small(optimizer="npg", npg_delta=0.02, lr_schedule="linear", iterations=6,
                batch_episodes=16, horizon=60, baseline="mlp", gae_lambda=0.95, hidden=[16, 16])
    result = train(cfg, tmp_path / "run", progress=False)
    ms = result.metrics
    assert [m["step_size"] for m in ms] == pytest.approx([0.02 * (1 - i / 6) for i in range(6)])
    assert not any(m["skipped_update"] for m in ms)
    # The KL's quadratic model is exact to second order only: single steps overshoot
    # delta by up to ~2.6x here (measured), the typical step is close to it.
    ratios = [m["kl"] / m["step_size"] for m in ms]
    assert all(0.3 < r < 3.0 for r in ratios), ratios
    assert float(np.median(ratios)) == pytest.approx(1.0, abs=0.3), ratios
    assert ms[-1]["explained_variance"] > 0  # the baseline is fit alongside
    assert make_optimizer("npg", [], 0.1, npg_delta=0.02).state_dict()["delta"] == 0.02


def test_a_nonfinite_action_at_a_masked_step_does_not_poison_the_update():
    from mjrl.reinforce import surrogate
    from mjrl.trajectories import Trajectories

    torch.manual_seed(0)
    policy = GaussianMLP(3, 2, hidden=(8,))
    H, N = 5, 4
    obs, act = torch.randn(H, N, 3), torch.randn(H, N, 2)
    mask = torch.ones(H, N)
    mask[3:, 1] = 0.0  # episode 1 diverged at step 3: its action there was NaN
    adv = torch.randn(H, N)

    def traj(a):
        return Trajectories(obs=obs, raw_obs=obs, act=a, cost=torch.zeros(H, N), mask=mask,
                            terminated=torch.zeros(N, dtype=torch.bool),
                            diverged=torch.tensor([False, True, False, False]),
                            final_obs=obs[-1], qpos=None, time=np.zeros((H + 1, N)))

    bad = act.clone()
    bad[3, 1] = float("nan")
    bad[4, 1] = float("inf")
    params = list(policy.parameters())
    clean_loss = surrogate(policy, traj(act), adv)
    loss = surrogate(policy, traj(bad), adv)
    assert torch.isfinite(loss) and torch.equal(loss, clean_loss)
    for g, g0 in zip(torch.autograd.grad(loss, params),
                     torch.autograd.grad(clean_loss, params), strict=True):
        assert torch.isfinite(g).all() and torch.allclose(g, g0)
