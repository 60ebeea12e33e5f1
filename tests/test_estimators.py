import numpy as np
import torch

from mjrl.estimators import MLPBaseline, cost_to_go, discounted_cumsum, normalize


def test_cost_to_go_hand_computed():
    # One episode of 3 steps, costs 1, 2, 3 and gamma = 0.5:
    # C_2 = 3, C_1 = 2 + 0.5 * 3 = 3.5, C_0 = 1 + 0.5 * 3.5 = 2.75.
    cost = torch.tensor([[1.0], [2.0], [3.0]])
    mask = torch.ones(3, 1)
    torch.testing.assert_close(cost_to_go(cost, mask, 0.5), torch.tensor([[2.75], [3.5], [3.0]]))


def test_cost_to_go_undiscounted_is_reverse_cumsum():
    cost = torch.tensor([[1.0, 4.0], [2.0, 5.0], [3.0, 6.0]])
    out = cost_to_go(cost, torch.ones(3, 2), 1.0)
    torch.testing.assert_close(out, torch.tensor([[6.0, 15.0], [5.0, 11.0], [3.0, 6.0]]))


def test_cost_to_go_ignores_masked_steps():
    # The episode terminated after step 1; steps 2 and 3 are absorbing and cost nothing.
    cost = torch.tensor([[1.0], [1.0], [9.0], [9.0]])
    mask = torch.tensor([[1.0], [1.0], [0.0], [0.0]])
    out = cost_to_go(cost, mask, 0.9)
    torch.testing.assert_close(out, torch.tensor([[1.9], [1.0], [0.0], [0.0]]))


def test_cost_to_go_bootstrap_at_truncation():
    cost = torch.tensor([[1.0], [1.0]])
    out = cost_to_go(cost, torch.ones(2, 1), 0.5, bootstrap=torch.tensor([4.0]))
    # C_1 = 1 + 0.5 * 4 = 3, C_0 = 1 + 0.5 * 3 = 2.5
    torch.testing.assert_close(out, torch.tensor([[2.5], [3.0]]))


def test_discounted_cumsum_matches_python_loop():
    rng = np.random.default_rng(0)
    x = torch.from_numpy(rng.normal(size=(20, 3)))
    expected = torch.zeros_like(x)
    running = torch.zeros(3, dtype=x.dtype)
    for h in reversed(range(20)):
        running = x[h] + 0.97 * running
        expected[h] = running
    torch.testing.assert_close(discounted_cumsum(x, 0.97), expected)


def test_baseline_fits_a_simple_function():
    torch.manual_seed(0)
    obs = torch.randn(50, 40, 2)
    target = 3.0 * obs[..., 0] - obs[..., 1] + 10.0
    mask = torch.ones(50, 40)
    base = MLPBaseline(2, hidden=(32,), lr=1e-2, epochs=60, minibatch=256)
    before = ((base.predict(obs) - target) ** 2).mean()
    base.fit(obs, target, mask, torch.Generator().manual_seed(0))
    after = ((base.predict(obs) - target) ** 2).mean()
    assert after < 0.05 * before


def test_normalize_advantages():
    adv = torch.tensor([[1.0, 2.0], [3.0, 100.0]])
    mask = torch.tensor([[1.0, 1.0], [1.0, 0.0]])
    out = normalize(adv, mask)
    assert out[1, 1] == 0
    valid = out[mask.bool()]
    assert abs(float(valid.mean())) < 1e-6 and abs(float(valid.std()) - 1) < 1e-5
