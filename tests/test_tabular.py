"""Exactness tests of `mjrl.tabular`: the 5-state chain and its partially observable
version, the three-action maze with a terminal goal, the policy protocol, belief states.

States are written 1..5 in the comments of the chain and 0..4 in code. The
Monte-Carlo checks here weigh the explicit tabular scores with `mjrl.estimators.psi`
(`mjrl.reinforce.gradient_samples`); tests/test_training_gradient.py checks the
gradient the trainer applies (`surrogate`, `update`, `npg_update`).
"""

import math

import numpy as np
import pytest
import torch

from mjrl import tabular as tb
from mjrl.baselines import LinearBaseline, TimeMeanBaseline
from mjrl.estimators import psi
from mjrl.reinforce import gradient_samples, sgd_step

FORMS = ("total", "cost-to-go", "advantage")


def sigmoid(x):
    return 1.0 / (1.0 + math.exp(-x))


# -- (a) the exact gradient -----------------------------------------------------------
def test_exact_J_and_gradient_at_zero_match_closed_form():
    # Closed form, by hand. Start in 3, H = 5, q = P(L) = 1 - sigmoid(theta). Every step
    # costs 1 except (state 1, L), so J = 5 - E[N], N = #steps in state 1 choosing L.
    # P(s_3 = 1) = q^2 (LL); P(s_4 = 1) = q^3 (LLL); P(s_5 = 1) = q^4 + 3 p q^3
    # (LLLL, LLRL, LRLL, RLLL). E[N] = q (q^2 + q^3 + q^4 + 3 p q^3) = q^3 + 4 q^4 - 2 q^5.
    # At theta = 0, q = 1/2: E[N] = 1/8 + 1/4 - 1/16 = 5/16, J = 75/16 = 4.6875.
    # dE[N]/dq = 3 q^2 + 16 q^3 - 10 q^4 = 3/4 + 2 - 5/8 = 17/8; dq/dtheta = -1/4,
    # so dJ/dtheta = +17/8 * 1/4 = 17/32.
    model, policy = tb.chain(start_state=3, horizon=5), tb.SigmoidPolicy(0.0)
    assert tb.exact_J(model, policy) == pytest.approx(75 / 16, abs=1e-12)
    assert tb.exact_gradient(model, policy)[0] == pytest.approx(17 / 32, abs=1e-12)


@pytest.mark.parametrize("theta,start,discount", [(0.0, 3, 1.0), (0.7, 2, 1.0),
                                                  (-1.3, 4, 0.8), (0.4, 3, 0.5)])
def test_enumerated_gradient_matches_finite_difference_and_dp(theta, start, discount):
    model = tb.chain(start_state=start, horizon=5, discount=discount)
    policy = tb.SigmoidPolicy(theta)
    exact = tb.exact_gradient(model, policy)[0]
    eps = 1e-5
    fd = (tb.exact_J(model, policy.with_theta(theta + eps))
          - tb.exact_J(model, policy.with_theta(theta - eps))) / (2 * eps)
    assert exact == pytest.approx(fd, abs=1e-8)
    # Third form with the exact Q, by dynamic programming: no enumeration involved.
    assert tb.q_form_gradient(model, policy)[0] == pytest.approx(exact, abs=1e-12)


def test_pomdp_enumerated_gradient_matches_finite_difference():
    # Per-observation policy P(R | o) = sigmoid(theta_o) on the l/r chain with failures.
    model = tb.chain(start_state=3, horizon=4, fail_prob=0.5, observe="lr", discount=0.9)
    theta = np.array([0.3, -0.8])
    policy = tb.SigmoidPolicy(theta, per_observation=True)
    exact = tb.exact_gradient(model, policy)
    total_prob = tb.exact_expectation(model, policy, lambda o, a, c: 1.0)
    assert total_prob == pytest.approx(1.0, abs=1e-12)
    for k in range(2):
        e = np.eye(2)[k] * 1e-5
        fd = (tb.exact_J(model, policy.with_theta(theta + e))
              - tb.exact_J(model, policy.with_theta(theta - e))) / 2e-5
        assert exact[k] == pytest.approx(fd, abs=1e-8)


# -- (b) Monte-Carlo means of every form are unbiased -------------------------------------
def _baseline_from_independent_batch(model, policy, rng):
    # Fitted on other episodes than the ones it is used on, so it does not depend on a_h.
    fit_batch = tb.sample(model, policy, 4000, rng)
    base = LinearBaseline(model.n_obs, model.horizon, model.discount)
    base.fit(fit_batch)
    return base


@pytest.mark.parametrize("discount,discount_from", [(1.0, "start"), (0.8, "start"),
                                                    (0.8, "step")])
def test_monte_carlo_mean_of_each_form_matches_exact(discount, discount_from):
    model = tb.chain(start_state=3, horizon=5, discount=discount)
    policy = tb.SigmoidPolicy(0.3)
    if discount_from == "start":
        exact = tb.exact_gradient(model, policy)[0]
    else:  # the heuristic is not a gradient of J; its exact expectation by enumeration
        exact = tb.exact_heuristic_gradient(model, policy)[0]
    rng = np.random.default_rng(1)
    base = _baseline_from_independent_batch(model, policy, rng)
    batch = tb.sample(model, policy, 20000, rng)
    for form in FORMS:
        b = base.predict(batch) if form == "advantage" else None
        w = psi(batch.cost, batch.mask, discount, form, discount_from, baseline=b)
        g = gradient_samples(w, batch.scores, batch.mask)[:, 0]
        z = (g.mean() - exact) / (g.std() / math.sqrt(len(g)))
        assert abs(float(z)) < 4.0, (form, float(g.mean()), exact)


def test_gae_is_unbiased_with_lambda_one_and_equals_form_3():
    model = tb.chain(start_state=3, horizon=5, discount=0.9)
    policy = tb.SigmoidPolicy(-0.2)
    rng = np.random.default_rng(2)
    base = _baseline_from_independent_batch(model, policy, rng)
    batch = tb.sample(model, policy, 500, rng)
    b = base.predict(batch)
    plain = psi(batch.cost, batch.mask, 0.9, "advantage", baseline=b)
    via_gae = psi(batch.cost, batch.mask, 0.9, "advantage", baseline=b, gae_lambda=1.0 - 1e-12)
    torch.testing.assert_close(via_gae, plain, atol=1e-9, rtol=0)


# -- (c) variance ordering ---------------------------------------------------------------
def test_variance_ordering_form1_ge_form2_ge_form3():
    model = tb.chain(start_state=3, horizon=5)
    policy = tb.SigmoidPolicy(0.0)
    rng = np.random.default_rng(3)
    batch = tb.sample(model, policy, 20000, rng)
    _, V = tb.dp_values(model, policy)
    exact_v = torch.from_numpy(V[np.arange(5)[:, None], batch.state])  # b = V_h(s_h)
    fitted = _baseline_from_independent_batch(model, policy, rng).predict(batch)
    time_mean = TimeMeanBaseline(5, 1.0)
    time_mean.fit(tb.sample(model, policy, 4000, rng))

    def var(form, b=None):
        w = psi(batch.cost, batch.mask, 1.0, form, baseline=b)
        return float(gradient_samples(w, batch.scores, batch.mask)[:, 0].var())

    v1, v2 = var("total"), var("cost-to-go")
    v3_exact, v3_fit, v3_time = var("advantage", exact_v), var("advantage", fitted), \
        var("advantage", time_mean.predict(batch))
    # Measured (seed 3): about 22.8, 9.0, then 0.72 (true V), 0.73 (linear fit), 1.16 (time mean).
    assert v1 > 2.0 * v2
    assert v2 > 5.0 * v3_exact and v2 > 5.0 * v3_fit and v2 > 3.0 * v3_time
    assert v3_exact <= v3_fit * 1.05


# -- (d) the notes' worked trajectories ----------------------------------------------------
def _path(tokens):
    """'3 L 2 R 3' -> states (0-based, one per action) and actions."""
    states = [int(t) - 1 for t in tokens[0::2]][:-1]
    actions = [tb.L if t == "L" else tb.R for t in tokens[1::2]]
    return np.array(states)[:, None], np.array(actions)[:, None]


def _sample_gradient(policy, tokens, form):
    model = tb.chain(start_state=3, horizon=len(tokens) // 2)
    s, a = _path(tokens)
    batch = tb.make_batch(model, policy, s, s, a)
    w = psi(batch.cost, batch.mask, 1.0, form)
    return float(gradient_samples(w, batch.scores, batch.mask)[0, 0])


TAU1 = "3 L 2 R 3 R 4 R 5".split()
TAU2 = "3 L 2 L 1 L 1 R 2".split()


def test_worked_trajectory_1_at_theta_0():
    # The notes list 5 states and 4 actions; a step is (state, action), so 4 steps here.
    # theta = 0: sigmoid = 1/2, score(R) = 1 - 1/2 = +1/2, score(L) = -1/2.
    # Costs: L from 3 -> 1, R from 2 -> 1, R from 3 -> 1, R from 4 -> 1; c(tau) = 4.
    # Form 1: c(tau) * sum of scores = 4 * (-1/2 + 1/2 + 1/2 + 1/2) = 4 * 1 = 4.
    # Form 2: cost-to-go 4, 3, 2, 1: 4(-1/2) + 3(1/2) + 2(1/2) + 1(1/2) = -2 + 3 = 1.
    policy = tb.SigmoidPolicy(0.0)
    assert _sample_gradient(policy, TAU1, "total") == pytest.approx(4.0, abs=1e-12)
    assert _sample_gradient(policy, TAU1, "cost-to-go") == pytest.approx(1.0, abs=1e-12)


def test_worked_trajectory_2_at_theta_0_and_after_the_update():
    # Costs: L from 3 -> 1, L from 2 -> 1, L from 1 -> 0 (the free move), R from 1 -> 1.
    # c(tau) = 3. Scores at theta = 0: -1/2, -1/2, -1/2, +1/2 (sum -1).
    # Form 1: 3 * (-1) = -3.
    # Form 2: cost-to-go 3, 2, 1, 1: 3(-1/2) + 2(-1/2) + 1(-1/2) + 1(1/2) = -2.5.
    policy = tb.SigmoidPolicy(0.0)
    assert _sample_gradient(policy, TAU2, "total") == pytest.approx(-3.0, abs=1e-12)
    assert _sample_gradient(policy, TAU2, "cost-to-go") == pytest.approx(-2.5, abs=1e-12)
    # The notes' update with eta = 0.1 after trajectory 1 (form 2, g = 1):
    # theta_1 = 0 - 0.1 * 1 = -0.1. There sigmoid(-0.1) = p = 0.47502081, so
    # score(R) = 1 - p = 0.52497919 and score(L) = -p; form 2 on trajectory 2 gives
    # -(3 + 2 + 1) p + 1 (1 - p) = 1 - 7p = -2.32514567.
    theta1 = float(sgd_step(torch.tensor(0.0), torch.tensor(
        _sample_gradient(policy, TAU1, "cost-to-go")), 0.1))
    assert theta1 == pytest.approx(-0.1, abs=1e-7)
    p = sigmoid(theta1)
    assert p == pytest.approx(0.47502081, abs=1e-8)
    got = _sample_gradient(tb.SigmoidPolicy(theta1), TAU2, "cost-to-go")
    assert got == pytest.approx(1 - 7 * p, abs=1e-9)
    assert got == pytest.approx(-2.32514567, abs=1e-7)


# -- the belief-state example ----------------------------------------------------------------
def test_belief_filter_reproduces_the_notes_sequence():
    model = tb.chain(start_state=3, fail_prob=0.5, observe="lr")
    l, r = 0, 1
    beliefs = tb.belief_filter(model, [("act", tb.L), ("observe", r), ("act", tb.L),
                                       ("observe", l)])
    # Start in 3: b = (0, 0, 1, 0, 0).
    # Go L (fails half the time): b = (0, 1/2, 1/2, 0, 0).
    # Observe r, P(r | s) = (0, .25, .5, .75, 1): b ∝ (0, 1/8, 1/4, 0, 0) = (0, 1/3, 2/3, 0, 0).
    # Go L: from 2 half stay, half to 1; from 3 half stay, half to 2:
    #   b = (1/6, 1/6 + 1/3, 1/3, 0, 0) = (1/6, 1/2, 1/3, 0, 0).
    # Observe l, P(l | s) = (1, .75, .5, .25, 0): b ∝ (1/6, 3/8, 1/6, 0, 0), total 17/24,
    #   b = (4/17, 9/17, 4/17, 0, 0).
    expected = [[0, 1 / 2, 1 / 2, 0, 0], [0, 1 / 3, 2 / 3, 0, 0],
                [1 / 6, 1 / 2, 1 / 3, 0, 0], [4 / 17, 9 / 17, 4 / 17, 0, 0]]
    for got, want in zip(beliefs, expected, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)


def _belief_groups(batch, h):
    """Episodes grouped by their history up to step h, (o_0..o_h, a_0..a_{h-1}):
    {history: column indices}."""
    keys = np.concatenate([batch.observation[:h + 1], batch.act[:h]], 0).T
    unique, which = np.unique(keys, axis=0, return_inverse=True)
    return {tuple(k): np.flatnonzero(which.ravel() == i) for i, k in enumerate(unique)}


def _belief_z(model, batch, h, filtered: bool, min_count: int = 1000) -> float:
    """The largest z of (frequency of each true state - the belief) over the histories
    up to step h seen at least min_count times. The belief is the one the sampler
    filtered and the policy acted on, or with filtered False the prediction before the
    update on o_h (`belief_predict` of step h-1's belief), which a working check rejects."""
    worst = 0.0
    for key, cols in _belief_groups(batch, h).items():
        if len(cols) < min_count:
            continue
        beliefs = batch.inputs[h, cols]  # [m, S]: one belief per history
        np.testing.assert_allclose(beliefs, beliefs[:1].repeat(len(cols), 0), atol=1e-12)
        b = (beliefs[0] if filtered else
             tb.belief_predict(model, batch.inputs[h - 1, cols[0]], key[2 * h]))
        freq = np.bincount(batch.state[h, cols], minlength=model.n_states) / len(cols)
        sd = np.sqrt(np.maximum(b * (1 - b), 1e-12) / len(cols))
        worst = max(worst, float(np.max(np.abs(freq - b) / sd)))
    return worst


def test_sampled_beliefs_are_the_state_distributions_given_the_history():
    """Monte Carlo: among sampled episodes with the same history of observations and
    moves, the true state is distributed as the belief the sampler filtered and the
    policy acted on; the notes' sequence (start 3, L, r, L, l) gives (4/17, 9/17, 4/17)."""
    model = tb.chain(start_state=3, horizon=3, fail_prob=0.5, observe="lr")
    theta = np.random.default_rng(3).normal(0.0, 1.0, 10)
    policy = tb.SoftmaxPolicy.tabular(5, 2, theta, acts_on="belief")
    batch = tb.sample(model, policy, 100_000, np.random.default_rng(0))
    for h in range(3):
        assert _belief_z(model, batch, h, filtered=True) < 5.0
    # power: the beliefs before the update on the step's observation are rejected
    assert _belief_z(model, batch, 1, filtered=False) > 10.0
    l, r = 0, 1
    notes = _belief_groups(batch, 2)[(l, r, l, tb.L, tb.L)]  # o_0 = l: start 3 shows l or r
    assert len(notes) > 1000
    np.testing.assert_allclose(batch.inputs[2, notes[0]], [4 / 17, 9 / 17, 4 / 17, 0, 0],
                               atol=1e-12)
    freq = np.bincount(batch.state[2, notes], minlength=5) / len(notes)
    np.testing.assert_allclose(freq, [4 / 17, 9 / 17, 4 / 17, 0, 0],
                               atol=5 * math.sqrt(0.25 / len(notes)))


def test_belief_update_rejects_an_impossible_observation():
    model = tb.chain(start_state=1, observe="lr")
    with pytest.raises(ValueError, match="probability 0"):
        tb.belief_update(model, model.start, 1)  # r is impossible in state 1


# -- the policy protocol: softmax over three actions, the Gaussian action, termination -------
def _finite_difference_J(model, policy, eps=1e-6):
    theta, out = policy.theta, np.zeros(policy.n_params)
    for k in range(policy.n_params):
        e = np.eye(policy.n_params)[k] * eps
        out[k] = (tb.exact_J(model, policy.with_theta(theta + e))
                  - tb.exact_J(model, policy.with_theta(theta - e))) / (2 * eps)
    return out


def _finite_difference_log_probs(policy, x, eps=1e-6):
    """d/dtheta log pi(a | x) for every action by central differences, ``[A, P]``."""
    out = []
    for k in range(policy.n_params):
        e = np.eye(policy.n_params)[k] * eps
        out.append((np.log(policy.with_theta(policy.theta + e).probs(x))
                    - np.log(policy.with_theta(policy.theta - e).probs(x))) / (2 * eps))
    return np.stack(out, -1)


def _maze_softmax():
    theta = np.random.default_rng(11).normal(0.0, 0.7, 15)
    return tb.three_action_maze(5, 0.8), tb.SoftmaxPolicy.tabular(5, 3, theta)


def test_softmax_policy_scores_are_the_derivatives_of_its_log_probabilities():
    _, policy = _maze_softmax()
    for o in range(5):
        p = policy.probs(o)
        assert p.shape == (3,) and p.sum() == pytest.approx(1.0, abs=1e-12)
        scores = policy.score(np.full(3, o), np.arange(3))
        np.testing.assert_allclose(scores, _finite_difference_log_probs(policy, o), atol=1e-8)
        # Its Fisher is E_a[g g^T] at o.
        np.testing.assert_allclose(policy.fisher(o), np.einsum("a,ap,aq->pq", p, scores, scores),
                                   atol=1e-12)


def test_three_action_softmax_gradient_by_enumeration_fd_and_the_q_form():
    model, policy = _maze_softmax()
    exact = tb.exact_gradient(model, policy)
    np.testing.assert_allclose(exact, _finite_difference_J(model, policy), atol=1e-8)
    np.testing.assert_allclose(tb.q_form_gradient(model, policy), exact, atol=1e-12)
    # The goal is terminal: no action is taken there, so its logits get no gradient.
    np.testing.assert_array_equal(exact[12:], 0.0)


def test_terminal_states_end_episodes_in_the_enumeration_and_the_sampler():
    model, policy = _maze_softmax()
    prob, batch = tb.enumerate_batch(model, policy)
    assert prob.sum() == pytest.approx(1.0, abs=1e-12)
    lengths = batch.mask.sum(0).numpy()
    p_terminated = float(prob @ batch.terminated.numpy())
    mean_length = float(prob @ lengths)
    assert 0.1 < p_terminated < 0.5 and mean_length < model.horizon
    # Masked steps cost nothing; a terminated episode's last acted step led into the goal.
    assert torch.all(batch.cost[batch.mask == 0] == 0)
    # Sampled episodes: termination rate and length agree with the enumeration.
    sampled = tb.sample(model, policy, 100_000, np.random.default_rng(0))
    n = sampled.n
    rate = float(sampled.terminated.double().mean())
    assert abs(rate - p_terminated) < 4.5 * math.sqrt(p_terminated * (1 - p_terminated) / n)
    lens = sampled.mask.sum(0).numpy()
    assert abs(lens.mean() - mean_length) < 4.5 * lens.std() / math.sqrt(n)
    assert np.all(sampled.state[sampled.mask.numpy() == 1] < 4)  # no action in the goal
    ended = sampled.mask.numpy()[:, sampled.terminated.numpy()]
    assert np.all(np.diff(ended, axis=0) <= 0)  # once ended, masked for good


def test_gaussian_threshold_policy_is_the_probit_of_its_gaussian_action():
    from scipy.stats import norm

    theta = np.array([-0.3, 0.3, -0.2, 0.5, 0.1, -0.4, 0.2])  # log sigma, w, b
    policy = tb.GaussianThresholdPolicy(theta, 5)
    sigma = math.exp(theta[0])
    for o in range(5):
        np.testing.assert_allclose(policy.probs(o)[tb.R], norm.cdf((theta[1 + o] + theta[-1])
                                                                   / sigma), atol=1e-12)
        np.testing.assert_allclose(policy.score(np.full(2, o), np.arange(2)),
                                   _finite_difference_log_probs(policy, o), atol=1e-7)
    # The torch module is the same Gaussian: mean w_o + b, log sigma; params in theta's order.
    module = policy.module()
    obs = torch.eye(5)
    mean, log_std = module.distribution(obs)
    np.testing.assert_allclose(mean[:, 0].detach().numpy(), theta[1:6] + theta[-1], atol=1e-6)
    assert float(log_std.detach()) == pytest.approx(theta[0], abs=1e-6)
    flat = torch.cat([p.detach().reshape(-1) for p in module.parameters()]).numpy()
    np.testing.assert_allclose(flat, theta, atol=1e-6)
    # Sampled moves: u > 0 is R, with the probit's frequency.
    rng = np.random.default_rng(0)
    a, u = policy.draw(np.full(200_000, 2), rng)
    np.testing.assert_array_equal(a == tb.R, u[:, 0] > 0)
    p = policy.probs(2)[tb.R]
    assert abs((a == tb.R).mean() - p) < 4.5 * math.sqrt(p * (1 - p) / len(a))


def test_gaussian_fisher_is_the_mean_outer_product_of_its_scores():
    # Monte Carlo over the Gaussian action (not the move), through the torch module.
    policy = tb.GaussianThresholdPolicy([-0.3, 0.3, -0.2, 0.5, 0.1, -0.4, 0.2], 5)
    module = policy.module()
    obs = torch.eye(5)[torch.full((40_000,), 3)]
    rng = np.random.default_rng(1)
    _, u = policy.draw(np.full(40_000, 3), rng)
    act = torch.from_numpy(u).float()
    logp = module.log_prob(obs, act)
    params = list(module.parameters())
    rows = []
    for i in range(0, len(logp), 4000):
        for lp in logp[i:i + 4000:100]:
            g = torch.autograd.grad(lp, params, retain_graph=True)
            rows.append(torch.cat([t.reshape(-1) for t in g]).double().numpy())
    g = np.array(rows)
    mc = g.T @ g / len(g)
    np.testing.assert_allclose(mc, policy.fisher(3), atol=0.35)


def test_softmax_module_log_prob_matches_the_policy():
    _, policy = _maze_softmax()
    module = policy.module()
    o = np.array([0, 1, 2, 3, 4, 2])
    a = np.array([0, 1, 2, 2, 1, 0])
    obs = torch.eye(5)[torch.from_numpy(o)]
    logp = module.log_prob(obs, torch.from_numpy(a)[:, None].float())
    np.testing.assert_allclose(logp.detach().numpy(), np.log(policy.probs(o)[np.arange(6), a]),
                               atol=1e-6)
    grad = [torch.autograd.grad(lp, module.theta, retain_graph=True)[0].numpy() for lp in logp]
    np.testing.assert_allclose(np.array(grad), policy.score(o, a), atol=1e-6)


# -- the belief state, by Monte Carlo -----------------------------------------------------------
def _belief_policy(theta):
    """Logit of R = theta_0 (E_b[s] - 2) + theta_1 (s = 0..4), of L = 0."""
    features = np.zeros((5, 2, 2))
    features[:, tb.R, 0] = np.arange(5) - 2.0
    features[:, tb.R, 1] = 1.0
    return tb.SoftmaxPolicy(theta, features, acts_on="belief")


def _history_groups(batch, h):
    """Episodes grouped by their history (o_0, a_0, ..., o_h): (inverse index, first of each)."""
    hist = np.concatenate([batch.observation[:h + 1], batch.act[:h]]).T
    _, first, inverse = np.unique(hist, axis=0, return_index=True, return_inverse=True)
    return inverse.reshape(-1), first


def _steps(batch, n, h):
    steps = []
    for j in range(h + 1):
        if j > 0:
            steps.append(("act", int(batch.act[j - 1, n])))
        steps.append(("observe", int(batch.observation[j, n])))
    return steps


def _calibration_z(model, batch, filter_model=None, min_count=2000):
    """max over histories seen >= min_count times and states of
    |frequency of s_h - b_h(s)| / binomial SE, with b from `belief_filter` on ``filter_model``."""
    filter_model = filter_model or model
    worst, groups = 0.0, 0
    for h in range(model.horizon):
        inverse, first = _history_groups(batch, h)
        counts = np.bincount(inverse)
        for g in np.flatnonzero(counts >= min_count):
            members = inverse == g
            try:
                b = tb.belief_filter(filter_model, _steps(batch, first[g], h))[-1]
            except ValueError:  # the filter's model calls this history impossible
                return math.inf, groups
            if filter_model is model:  # the sampler's inline filter is the reference one
                np.testing.assert_allclose(batch.inputs[h][members], np.broadcast_to(
                    b, (members.sum(), 5)), atol=1e-12)
            freq = np.bincount(batch.state[h][members], minlength=5) / counts[g]
            se = np.sqrt(b * (1 - b) / counts[g])
            with np.errstate(divide="ignore", invalid="ignore"):
                z = np.where(se > 0, np.abs(freq - b) / se, np.where(freq == b, 0.0, np.inf))
            worst, groups = max(worst, float(z.max())), groups + 1
    return worst, groups


def test_belief_filter_is_the_posterior_of_sampled_episodes():
    # The l/r chain with failures: sample hidden states, observations and a belief-state
    # policy's moves; among episodes with the same history, the hidden state's frequencies
    # are the filter's belief.
    model = tb.chain(start_state=3, horizon=4, fail_prob=0.5, observe="lr")
    policy = _belief_policy([0.8, -0.3])
    batch = tb.sample(model, policy, 200_000, np.random.default_rng(4))
    z, groups = _calibration_z(model, batch)
    assert groups >= 20 and z < 4.5, (z, groups)
    # Power: filters of the wrong model are rejected on the same episodes.
    no_failures = tb.chain(start_state=3, horizon=4, fail_prob=0.0, observe="lr")
    fewer_failures = tb.chain(start_state=3, horizon=4, fail_prob=0.3, observe="lr")
    blind = tb.chain(start_state=3, horizon=4, fail_prob=0.5, observe="lr")
    blind.O = np.full((5, 2), 0.5)  # ignores what it observes
    for wrong in (no_failures, fewer_failures, blind):
        assert _calibration_z(model, batch, wrong)[0] > 4.5


def test_belief_state_policy_value_and_gradient_by_monte_carlo():
    model = tb.chain(start_state=3, horizon=4, fail_prob=0.5, observe="lr", discount=0.9)
    policy = _belief_policy([0.8, -0.3])
    prob, enumerated = tb.enumerate_batch(model, policy)
    assert prob.sum() == pytest.approx(1.0, abs=1e-12)
    J, grad = tb.exact_J(model, policy), tb.exact_gradient(model, policy)
    np.testing.assert_allclose(grad, _finite_difference_J(model, policy), atol=1e-8)
    batch = tb.sample(model, policy, 200_000, np.random.default_rng(5))
    discounts = 0.9 ** torch.arange(4, dtype=torch.float64)[:, None]
    cost = (batch.cost * discounts).sum(0).numpy()
    se = cost.std() / math.sqrt(len(cost))
    assert abs(cost.mean() - J) < 4.5 * se
    assert abs(cost.mean() - 0.99 * J) > 4.5 * se  # 1% off is detected
    w = psi(batch.cost, batch.mask, 0.9, "cost-to-go", "start")
    g = gradient_samples(w, batch.scores, batch.mask).numpy()
    z = (g.mean(0) - grad) / (g.std(0) / math.sqrt(len(g)))
    assert np.all(np.abs(z) < 4.5), z
    assert np.any(np.abs((g.mean(0) - 0.8 * grad) / (g.std(0) / math.sqrt(len(g)))) > 4.5)
