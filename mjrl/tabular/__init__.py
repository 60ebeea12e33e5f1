"""Tabular MDPs and POMDPs with exact J(theta) and dJ/dtheta, for exactness tests.

A tabular model is

    T[a, i, j] = P(s' = j | s = i, a)       transition matrices T_a   [A, S, S]
    c[a, i]    = immediate cost of a in i   cost vectors c_a          [A, S]
    start[i]   = P(s_0 = i)                                           [S]
    O[i, k]    = P(o = k | s = i)           observation model (POMDP) [S, K]
    terminal[i]: entering state i ends the episode (optional)         [S]
    horizon H, discount gamma

A trajectory is tau = (o_0, a_0, ..., o_{H-1}, a_{H-1}) with hidden states
s_0..s_{H-1}; an episode that enters a terminal state stops there (no action,
no cost after it). Small models are solved exactly by enumerating every
trajectory with nonzero probability:

    J(theta)  = sum_tau P_theta(tau) sum_h gamma^h c(s_h, a_h)
    dJ/dtheta = sum_tau P_theta(tau) (sum_h gamma^h c_h) (sum_h g_theta(a_h, x_h))   (form 1)

with g_theta = d/dtheta log pi the action score (`exact_J`, `exact_gradient`,
`exact_heuristic_gradient` for the "step" discount convention, `exact_fisher`);
and, for fully observable models, by dynamic programming with the exact
action-value function Q, the third form of the policy-gradient theorem
(`q_form_gradient`), an independent route to the same number. The third form
sums pi g Q over every action, so it needs Q(s, a) for actions not taken: it is
exact only here, where the model can be solved. The training estimators
(`mjrl.estimators.psi`) are sample estimates of the first two forms; their
"advantage" is the second form minus a baseline. `enumerate_batch` gives every
trajectory with its probability as one batch, so that `expected_estimate` is
the exact mean of any such estimator.

`sample` draws Monte-Carlo batches; `trajectories` turns one into the
`mjrl.trajectories.Trajectories` the trainer's functions (`psi`, `surrogate`,
`update`, `npg_update`) take: time-major float32 observations, actions, costs
and masks, and the terminated flags. `training_gradients` runs the trainer's
update path on such batches and returns the gradients it applies.

**The policy protocol.** A tabular policy is any object with

    n_params                 P, the number of parameters theta
    theta                    the parameters ``[P]``
    probs(x)     -> [..., A] pi(a | x)
    score(x, a)  -> [..., P] g_theta(a, x) = d/dtheta log pi(a | x)
    with_theta(theta)        the same policy at other parameters

where x is what the policy acts on: the observation index o (integer arrays
``[...]``), or, for a policy with ``acts_on = "belief"``, the belief vector b
(``[..., S]``, see below). Optionally:

    acts_on                  "observation" (default) or "belief"
    fisher(x)    -> [..., P, P]  the Fisher information of the policy's own action
                             distribution at x (default sum_a pi g g^T)
    draw(x, rng) -> (a, u)   a sample: the move a ``[...]`` (an index) and the action u
                             ``[..., act_dim]`` the learner records and scores (default:
                             a categorical draw from probs, u = a)
    module()     -> an nn.Module with ``log_prob(obs, act)``, the same policy in torch
                             for `mjrl.reinforce` (obs: the one-hot observation or the belief)

`SoftmaxPolicy` (any number of actions, logits linear in theta), its special
case `SigmoidPolicy` (two actions), and `GaussianThresholdPolicy` (a Gaussian
action u, as the MuJoCo policies have, which the environment turns into a
move; its Fisher is the Gaussian's, which `npg_update` uses) implement it.

**Belief states.** A belief-state policy acts on b_h(s) = P(s_h = s | o_0, a_0,
..., o_h), which `belief_update` / `belief_predict` compute exactly (Bayes'
rule, then the transition). The enumeration and the sampler run the same
filter along every trajectory, so a belief-state policy is solved and sampled
like any other.

States, actions and observations are 0-based indices here; the lecture
numbering of the chain's states is 1..5.

The modules: `models` (the arrays, the chain, the maze), `policies`, `exact`
(enumeration and dynamic programming), `sampling` (Monte-Carlo batches and their
`Trajectories`), `training` (the trainer's update path on them), `belief` (the
filter). Everything is re-exported here.
"""


from mjrl.tabular.belief import belief_filter, belief_predict, belief_update  # noqa: F401
from mjrl.tabular.exact import (  # noqa: F401
    dp_values,
    enumerate_batch,
    enumerate_trajectories,
    exact_expectation,
    exact_fisher,
    exact_gradient,
    exact_heuristic_gradient,
    exact_J,
    expected_estimate,
    q_form_gradient,
)
from mjrl.tabular.models import L, R, TabularModel, chain, three_action_maze  # noqa: F401
from mjrl.tabular.policies import (  # noqa: F401
    GaussianThresholdPolicy,
    SigmoidPolicy,
    SoftmaxModule,
    SoftmaxPolicy,
    policy_fisher,
)
from mjrl.tabular.sampling import TabularBatch, make_batch, sample, trajectories  # noqa: F401
from mjrl.tabular.training import ValueBaseline, training_gradients, trajectory_batches  # noqa: F401
