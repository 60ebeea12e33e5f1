import torch

from mjrl.policies import GaussianMLP, gaussian_log_prob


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
