import pytest
import torch

from mjrl.policies import (
    POLICIES,
    GaussianLinear,
    GaussianMLP,
    OpenLoopGaussian,
    RecurrentGaussian,
    TimeVaryingGaussian,
    gaussian_log_prob,
    make_policy,
)

H, N, OBS, ACT = 6, 5, 3, 2


def build(kind, **kw):
    torch.manual_seed(0)
    return make_policy(kind, OBS, ACT, H, hidden=(7, 5), **kw)


def randomize(policy, scale=0.5):
    """Move every parameter off its initial value so no score term is trivially 0."""
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(scale * torch.randn(p.shape, generator=g))


CASES = [(kind, {}) for kind in POLICIES] + [
    ("mlp", {"state_dependent_std": True}), ("gru", {"state_dependent_std": True}),
    ("mlp", {"activation": "relu"}), ("mlp", {"activation": "elu"}),
    ("time-varying", {"state_dependent_std": True}),
]


def autograd_score(policy, obs, act):
    """d log pi(a[h,n] | tau[h,n]) / d theta, one backward pass per sample."""
    logp = policy.log_prob(obs, act)
    names, params = zip(*policy.named_parameters(), strict=True)
    rows = [torch.autograd.grad(lp, params, retain_graph=True, allow_unused=True)
            for lp in logp.reshape(-1)]
    out = {}
    for j, (name, p) in enumerate(zip(names, params, strict=True)):
        grads = [r[j] if r[j] is not None else torch.zeros_like(p) for r in rows]
        out[name] = torch.stack(grads).reshape(*logp.shape, *p.shape)
    return out


@pytest.mark.parametrize("kind,kw", CASES, ids=[f"{k}-{kw}" for k, kw in CASES])
def test_analytic_score_matches_autograd(kind, kw):
    policy = build(kind, **kw)
    randomize(policy)
    g = torch.Generator().manual_seed(2)
    obs = torch.randn(H, N, OBS, generator=g)
    act = 2.0 * torch.randn(H, N, ACT, generator=g)
    ours = policy.score(obs, act)
    ref = autograd_score(policy, obs, act)
    assert set(ours) == set(ref)
    for name in ref:
        scale = max(1.0, float(ref[name].abs().max()))  # float32 on large scores
        torch.testing.assert_close(ours[name], ref[name], atol=1e-5 * scale, rtol=1e-4,
                                   msg=name)


def test_log_std_clamp_zeroes_its_score_outside_the_bounds():
    policy = GaussianMLP(OBS, ACT, hidden=(4,), min_log_std=-1.0, max_log_std=0.5)
    with torch.no_grad():
        policy.log_std_param.copy_(torch.tensor([3.0, 0.0]))  # first above the bound
    obs, act = torch.randn(H, N, OBS), torch.randn(H, N, ACT)
    s = policy.score(obs, act)["log_std_param"]
    assert torch.all(s[..., 0] == 0) and torch.any(s[..., 1] != 0)
    torch.testing.assert_close(s, autograd_score(policy, obs, act)["log_std_param"])


@pytest.mark.parametrize("kind,kw", CASES[:6], ids=list(POLICIES))
def test_expected_score_is_zero(kind, kw):
    # E[g(a, tau_h) | tau_h] = 0: fix one history, sample many actions a ~ pi(. | tau_h).
    policy = build(kind, **kw)
    randomize(policy)
    # Per-sample recurrent weight scores are [H, M, gates, inputs]: fewer samples there.
    M = 400 if kind in ("gru", "lstm") else 20000
    obs = torch.randn(H, 1, OBS, generator=torch.Generator().manual_seed(3)).expand(H, M, OBS)
    with torch.no_grad():
        mean, log_std = policy.distribution(obs)
    gen = torch.Generator().manual_seed(4)
    act = mean + log_std.exp() * torch.randn(mean.shape, generator=gen)
    for name, s in policy.score(obs, act).items():
        s = s.reshape(H, M, -1)
        mean_s, se = s.mean(1), s.std(1) / M ** 0.5
        z = mean_s / se.clamp_min(1e-12)
        assert torch.all(z.abs() < 5.0), (name, float(z.abs().max()))


def test_log_prob_matches_torch_normal():
    torch.manual_seed(0)
    policy = GaussianMLP(4, 3, hidden=(16,), init_log_std=-0.3)
    with torch.no_grad():
        policy.log_std_param.copy_(torch.tensor([-1.0, 0.2, 0.7]))
    obs = torch.randn(50, 4)
    act = torch.randn(50, 3) * 2
    expected = torch.distributions.Normal(policy(obs), policy.log_std.exp()).log_prob(act).sum(-1)
    torch.testing.assert_close(policy.log_prob(obs, act), expected, rtol=1e-6, atol=1e-6)


def test_log_prob_gradient_matches_torch_normal():
    mean = torch.randn(7, 2, requires_grad=True)
    log_std = torch.randn(2, requires_grad=True)
    act = torch.randn(7, 2)
    ours = torch.autograd.grad(gaussian_log_prob(act, mean, log_std).sum(), [mean, log_std])
    ref = torch.autograd.grad(
        torch.distributions.Normal(mean, log_std.exp()).log_prob(act).sum(), [mean, log_std])
    for a, b in zip(ours, ref, strict=True):
        torch.testing.assert_close(a, b)


def test_deterministic_mode_is_the_mean_and_sampling_is_seeded():
    policy = GaussianMLP(3, 2)
    obs = torch.randn(5, 3)
    torch.testing.assert_close(policy.act(obs, deterministic=True), policy(obs).detach())
    a1 = policy.act(obs, torch.Generator().manual_seed(3))
    a2 = policy.act(obs, torch.Generator().manual_seed(3))
    torch.testing.assert_close(a1, a2)
    assert not torch.allclose(a1, policy(obs).detach())


def test_log_std_is_clamped():
    policy = GaussianMLP(2, 1, min_log_std=-2.0, max_log_std=1.0)
    with torch.no_grad():
        policy.log_std_param.fill_(5.0)
    assert policy.log_std.item() == 1.0


def test_linear_policy_is_affine_and_shares_the_mlp_code():
    policy = GaussianLinear(OBS, ACT)
    assert isinstance(policy, GaussianMLP) and len(policy.trunk) == 0
    randomize(policy)
    obs = torch.randn(10, OBS)
    W, b = policy.mean_layer.weight, policy.mean_layer.bias
    torch.testing.assert_close(policy(obs), obs @ W.T + b)


def _rollout(policy, obs, deterministic, seed=5):
    """What mjrl.rollout does with a sequential policy: step() with carried memory."""
    gen = torch.Generator().manual_seed(seed)
    memory = policy.initial_memory(obs.shape[1])
    acts = []
    for h in range(obs.shape[0]):
        a, memory = policy.step(obs[h], h, memory, generator=gen, deterministic=deterministic)
        acts.append(a)
    return torch.stack(acts)


@pytest.mark.parametrize("kind", POLICIES)
def test_rollout_steps_agree_with_the_sequence_distribution(kind):
    # The deterministic rollout reproduces the mean that log_prob scores, step by step,
    # so what was sampled is exactly what gets scored.
    policy = build(kind)
    randomize(policy)
    obs = torch.randn(H, N, OBS)
    torch.testing.assert_close(_rollout(policy, obs, True), policy(obs).detach(),
                               atol=1e-6, rtol=1e-5)
    a1, a2 = _rollout(policy, obs, False), _rollout(policy, obs, False)
    torch.testing.assert_close(a1, a2)


def test_time_varying_policy_depends_on_the_step():
    policy = TimeVaryingGaussian(OBS, ACT, H, hidden=(8,))
    randomize(policy)
    obs = torch.randn(1, N, OBS).expand(H, N, OBS)  # the same observation at every step
    mean = policy(obs).detach()
    assert not torch.allclose(mean[0], mean[-1])


def test_open_loop_policy_ignores_observations():
    policy = OpenLoopGaussian(OBS, ACT, H)
    randomize(policy)
    m1, m2 = policy(torch.randn(H, N, OBS)), policy(torch.randn(H, N, OBS))
    torch.testing.assert_close(m1, m2)
    torch.testing.assert_close(m1[:, 0], policy.mean_table)


@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_recurrent_gradient_flows_through_the_whole_sequence(cell):
    policy = RecurrentGaussian(OBS, ACT, cell, size=8)
    randomize(policy)
    obs = torch.randn(H, N, OBS, requires_grad=True)
    act = torch.randn(H, N, ACT)
    # log pi at the last step depends on the first observation: memory, and BPTT.
    (grad,) = torch.autograd.grad(policy.log_prob(obs, act)[-1].sum(), obs)
    assert grad[0].abs().sum() > 0
    # Memory resets at episode start: an episode's h = 0 output ignores anything before.
    m_full = policy(obs).detach()
    m_alone = policy(obs[:1]).detach()
    torch.testing.assert_close(m_full[0], m_alone[0])


@pytest.mark.parametrize("activation", ["tanh", "relu", "elu"])
@pytest.mark.parametrize("state_dependent_std", [False, True])
@pytest.mark.parametrize("hidden", [(64, 64), ()])
def test_act_agrees_with_the_distribution(activation, state_dependent_std, hidden):
    """act (in blocks of 32 rows) gives distribution's action (one matrix product
    per layer) to float32 rounding, and draws its noise as distribution would."""
    torch.manual_seed(1)
    policy = GaussianMLP(17, 6, hidden=hidden, activation=activation,
                         state_dependent_std=state_dependent_std)
    obs, eps = 3 * torch.randn(64, 17), torch.randn(64, 6)
    with torch.no_grad():
        mean, log_std = policy.distribution(obs)
        close = {"atol": 1e-6, "rtol": 1e-5}
        torch.testing.assert_close(policy.act(obs, deterministic=True), mean, **close)
        torch.testing.assert_close(policy.act(obs, noise=eps), mean + torch.exp(log_std) * eps,
                                   **close)
        mu, z = policy.mean_features(obs)
        sigma = torch.exp(policy._act_log_std(z))
        assert torch.equal(policy.act(obs, noise=eps), mu + sigma * eps)
        g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
        drawn = mu + sigma * torch.randn(mean.shape, generator=g2)
        assert torch.equal(policy.act(obs, generator=g1), drawn)


@pytest.mark.parametrize("kind,kw", CASES)
def test_acting_on_a_block_of_episodes_gives_their_actions_in_the_whole_batch(kind, kw):
    """The sampler's lanes act on blocks of the batch starting at multiples of 32
    episodes: each must get bit for bit what it gets inside the whole batch, over
    several steps (with memory)."""
    torch.manual_seed(2)
    policy = make_policy(kind, 17, 6, 8, hidden=(64, 64), **kw)
    randomize(policy, 0.1)
    obs, eps = 3 * torch.randn(8, 70, 17), torch.randn(8, 70, 6)

    def run(rows):
        memory = policy.initial_memory(70)
        if memory is not None:
            memory = (tuple(m[:, rows] for m in memory) if isinstance(memory, tuple)
                      else memory[:, rows])
        out = []
        for h in range(8):
            a, memory = policy.step(obs[h, rows], h, memory, noise=eps[h, rows])
            out.append(a)
        return torch.stack(out)

    whole = run(slice(0, 70))
    for lo, hi in ((0, 32), (32, 64), (0, 64), (32, 70), (64, 70)):  # lanes' blocks
        assert torch.equal(run(slice(lo, hi)), whole[:, lo:hi]), (lo, hi)
