"""Exact checks of the AMPO chapter's theory on small random MDPs (float64, exact Q).

Examples 3.6 and 3.7: tabular AMPO is projected Q-ascent for l2 and NPG for the negative entropy.
Lemma 4.1 / Proposition 4.2: every step improves V^t(s) at every state, by at least the symmetrised
Bregman term. Theorem 4.3: the sublinear bound for constant step sizes and the linear bound for
step sizes growing as (18), with V* from value iteration and nu, D*_0 computed from the MDP.
"""

from __future__ import annotations

import numpy as np
import pytest

import mpo
from mpo.rl import projections as P
from mpo.rl import tabular as T

MAPS = [
    ("negentropy", {}), ("l2", {}), ("tsallis", {"q": 1.5}), ("tsallis", {"q": 0.5}), ("sinh", {"b": 1.0}),
    ("tanh", {}), ("eps_negentropy", {"eps": 0.05}),
]
IDS = ["negentropy", "l2", "tsallis1.5", "tsallis0.5", "sinh", "tanh", "eps0.05"]
MDPS = [(5, 3, 0.9, 1), (8, 4, 0.8, 2), (6, 6, 0.95, 3)]  # (S, A, gamma, seed)


def mdp_of(spec, branching=None):
    S, A, gamma, seed = spec
    return T.random_mdp(S, A, gamma=gamma, seed=seed, branching=branching)


# --------------------------------------------------------------------------------------------------
# Exact evaluation
# --------------------------------------------------------------------------------------------------

def test_policy_evaluation_solves_the_bellman_equations():
    mdp = mdp_of(MDPS[1], branching=3)
    pi = np.random.default_rng(0).dirichlet(np.ones(mdp.n_actions), size=mdp.n_states)
    V, Q = T.policy_evaluation(mdp, pi)
    np.testing.assert_allclose(V, (pi * (mdp.r + mdp.gamma * mdp.P @ V)).sum(-1), atol=1e-12)
    np.testing.assert_allclose(V, (pi * Q).sum(-1), atol=1e-12)
    assert np.all(V >= 0) and np.all(V <= 1 / (1 - mdp.gamma))
    d = T.visitation(mdp, pi, np.eye(mdp.n_states))
    np.testing.assert_allclose(d.sum(-1), 1.0, atol=1e-12)
    # V(s) = <d_s, r_pi> / (1 - gamma)
    np.testing.assert_allclose(d @ (pi * mdp.r).sum(-1) / (1 - mdp.gamma), V, atol=1e-12)


def test_value_iteration_is_optimal():
    mdp = mdp_of(MDPS[0])
    V, Q, pi = T.value_iteration(mdp)
    np.testing.assert_allclose(V, Q.max(-1), atol=1e-12)  # Bellman optimality
    rng = np.random.default_rng(1)
    for _ in range(20):
        other = rng.dirichlet(np.ones(mdp.n_actions) * 0.3, size=mdp.n_states)
        assert np.all(T.policy_evaluation(mdp, other)[0] <= V + 1e-12)


# --------------------------------------------------------------------------------------------------
# Examples 3.6 and 3.7
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("spec", MDPS)
@pytest.mark.parametrize("schedule", ["constant", "geometric"])
def test_ampo_negentropy_is_npg(spec, schedule):
    """Example 3.7 (L5910-5925): with h the negative entropy, tabular AMPO is NPG."""
    mdp = mdp_of(spec)
    etas = T.step_sizes(schedule, 0.3, 40, nu=4.0)
    ref = T.npg(mdp, etas)
    for method in ("auto", "bisection"):
        run = T.policy_mirror_descent(mdp, "negentropy", etas, method=method)
        np.testing.assert_allclose(run.policies, ref.policies, rtol=0, atol=1e-10, err_msg=method)
        np.testing.assert_allclose(run.values, ref.values, rtol=0, atol=1e-10)
    assert np.max(np.abs(ref.policies[-1] - ref.policies[0])) > 0.3  # the runs went somewhere


@pytest.mark.parametrize("spec", MDPS)
@pytest.mark.parametrize("schedule", ["constant", "geometric"])
def test_ampo_l2_is_projected_q_ascent(spec, schedule):
    """Example 3.6 (L5873-5893, eq. (39)): with h = ||.||^2/2, tabular AMPO is Xiao's projected Q-ascent."""
    mdp = mdp_of(spec)
    etas = T.step_sizes(schedule, 0.05, 40, nu=4.0)
    ref = T.projected_q_ascent(mdp, etas)
    for method in ("auto", "bisection"):
        run = T.policy_mirror_descent(mdp, "l2", etas, method=method)
        np.testing.assert_allclose(run.policies, ref.policies, rtol=0, atol=1e-10, err_msg=method)
        np.testing.assert_allclose(run.values, ref.values, rtol=0, atol=1e-10)
    assert np.sum(ref.policies == 0) > 0  # exact zeros were reached (the boundary of the simplex)


def test_ampo_and_reference_differ_for_another_map():
    """The identities above are specific: tsallis(q=1.5) is neither NPG nor projected Q-ascent."""
    mdp = mdp_of(MDPS[0])
    etas = T.step_sizes("constant", 0.3, 10)
    run = T.policy_mirror_descent(mdp, {"name": "tsallis", "q": 1.5}, etas)
    assert np.max(np.abs(run.policies - T.npg(mdp, etas).policies)) > 1e-3
    assert np.max(np.abs(run.policies - T.projected_q_ascent(mdp, etas).policies)) > 1e-3


# --------------------------------------------------------------------------------------------------
# Lemma 4.1 and Proposition 4.2 with exact Q
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name,prm", MAPS, ids=IDS)
def test_monotone_improvement_at_every_state(name, prm):
    """Prop. 4.2 (L6045) with eps_approx = 0 and mu = delta_s for each s:
    V^{t+1}(s) - V^t(s) >= E_{s' ~ d^{t+1}_s} [D_h(pi^{t+1}, pi^t) + D_h(pi^t, pi^{t+1})](s') / (eta_t (1 - gamma)),
    through the three-point inequality eta <Q^t_s, pi^{t+1}_s - pi^t_s> >= D + D (Lemma 4.1) and the
    performance difference identity."""
    pot = P.potential(name, **prm)
    mdp = mdp_of(MDPS[1])
    etas = T.step_sizes("geometric", 0.2, 30, nu=3.0)
    run = T.policy_mirror_descent(mdp, pot, etas)
    for t, eta in enumerate(etas):
        pi0, pi1, y0, y1, Q = run.policies[t], run.policies[t + 1], run.mirror[t], run.mirror[t + 1], run.q_values[t]
        sym = ((y1 - y0) * (pi1 - pi0)).sum(-1)  # D(p, q) + D(q, p) = <grad h(p) - grad h(q), p - q>
        gain = (Q * (pi1 - pi0)).sum(-1)
        assert np.all(eta * gain >= sym - 1e-10), (t, eta * gain - sym)  # Lemma 4.1
        d1 = T.visitation(mdp, pi1, np.eye(mdp.n_states))  # row s: d^{t+1} from s_0 = s
        dV = run.values[t + 1] - run.values[t]
        np.testing.assert_allclose(dV, d1 @ gain / (1 - mdp.gamma), atol=1e-10)  # performance difference
        assert np.all(dV >= d1 @ sym / (eta * (1 - mdp.gamma)) - 1e-10), t  # Prop. 4.2, every state
    assert np.all(np.diff(run.values, axis=0) >= -1e-12)
    assert np.all(run.values[1] - run.values[0] > 1e-4)  # a real improvement, not a standstill


def test_symmetrised_divergence_uses_the_right_gradients():
    """The mirror coordinates carried by the run are grad h(pi^t): the symmetrised term equals
    D_h(pi^{t+1}, pi^t) + D_h(pi^t, pi^{t+1}) computed from h itself (maps without exact zeros)."""
    mdp = mdp_of(MDPS[0])
    for name, prm in (("negentropy", {}), ("tsallis", {"q": 0.5}), ("tanh", {})):
        pot = P.potential(name, **prm)
        run = T.policy_mirror_descent(mdp, pot, T.step_sizes("constant", 0.5, 5))
        p, q = run.policies[2], run.policies[1]
        sym = ((run.mirror[2] - run.mirror[1]) * (p - q)).sum(-1)
        np.testing.assert_allclose(sym, P.bregman_divergence(p, q, pot) + P.bregman_divergence(q, p, pot),
                                   rtol=1e-7, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Theorem 4.3 with exact Q (eps_approx = 0)
# --------------------------------------------------------------------------------------------------

def _optimum(mdp):
    V, _, pi_star = T.value_iteration(mdp)
    return float(mdp.mu @ V), pi_star


@pytest.mark.parametrize("name,prm", MAPS, ids=IDS)
def test_sublinear_rate_for_constant_step_sizes(name, prm):
    """V*(mu) - (1/T) sum_{t<T} V^t(mu) <= (1/T)(D*_0/((1 - gamma) eta_0) + nu/(1 - gamma)) for all T,
    nu the measured sup_t sup_s d*(s)/d^t(s) of the run (the smallest valid (A3) coefficient)."""
    pot = P.potential(name, **prm)
    mdp = mdp_of(MDPS[0])
    v_star, pi_star = _optimum(mdp)
    eta, n = 0.1, 120
    run = T.policy_mirror_descent(mdp, pot, T.step_sizes("constant", eta, n))
    nu = T.measured_mismatch(mdp, pi_star, run.policies)
    assert 1.0 <= nu <= T.mismatch_bound(mdp, pi_star)
    d0 = T.initial_divergence(mdp, pot, pi_star, run.policies[0])
    avg_gap = v_star - np.cumsum(run.values[:-1] @ mdp.mu) / np.arange(1, n + 1)
    bound = T.sublinear_bound(np.arange(1, n + 1), gamma=mdp.gamma, d0=d0, eta0=eta, nu=nu)
    assert np.all(avg_gap <= bound + 1e-12), np.max(avg_gap - bound)
    gap = v_star - run.values @ mdp.mu
    assert gap[-1] < 0.1 * gap[0]  # it converges (Tsallis q = 0.5 slowest: its tails decay polynomially)


@pytest.mark.parametrize("name,prm", MAPS, ids=IDS)
def test_linear_rate_for_geometric_step_sizes(name, prm):
    """Under (18), eta_{t+1} = eta_t nu/(nu - 1):
    V*(mu) - V^T(mu) <= (1 - 1/nu)^T (1 + D*_0/(eta_0 (nu - 1))) / (1 - gamma) for every T,
    first with nu = max_s d*(s)/((1 - gamma) mu(s)) (valid for any run), then with nu = 1.5, valid
    because the run's measured coefficient is below it: a bound that halves every 1.7 steps."""
    pot = P.potential(name, **prm)
    mdp = mdp_of(MDPS[0])
    v_star, pi_star = _optimum(mdp)
    for nu, n in ((T.mismatch_bound(mdp, pi_star), 120), (1.5, 40)):
        eta0 = 0.01
        run = T.policy_mirror_descent(mdp, pot, T.step_sizes("geometric", eta0, n, nu=nu))
        assert T.measured_mismatch(mdp, pi_star, run.policies) <= nu  # (A3) holds for this nu
        d0 = T.initial_divergence(mdp, pot, pi_star, run.policies[0])
        gap = v_star - run.values @ mdp.mu
        bound = T.linear_bound(np.arange(n + 1), gamma=mdp.gamma, d0=d0, eta0=eta0, nu=nu)
        assert np.all(gap <= bound + 1e-12), (nu, np.max(gap - bound))
        assert gap[-1] < 1e-4 * gap[0]
    # constant steps at the same eta0 are far slower: the growth is what buys the linear rate
    slow = T.policy_mirror_descent(mdp, pot, T.step_sizes("constant", eta0, 40))
    assert v_star - slow.values[-1] @ mdp.mu > 1e3 * max(gap[-1], 1e-12)


def test_mismatch_bound_is_at_least_one_over_one_minus_gamma():
    mdp = mdp_of(MDPS[2])
    _, pi_star = _optimum(mdp)
    assert T.mismatch_bound(mdp, pi_star) >= 1.0 / (1.0 - mdp.gamma) - 1e-9  # d* sums to 1, mu uniform


# --------------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------------

def test_errors_name_the_bad_value_and_the_fix():
    mdp = mdp_of(MDPS[0])
    with pytest.raises(mpo.ConfigError, match="nu > 1"):
        T.step_sizes("geometric", 0.1, 5, nu=1.0)
    with pytest.raises(mpo.ConfigError, match="unknown step-size schedule 'cosine'"):
        T.step_sizes("cosine", 0.1, 5)
    with pytest.raises(mpo.ConfigError, match="gamma must be in"):
        T.TabularMDP(mdp.P, mdp.r, 1.0, mdp.mu)
    with pytest.raises(mpo.InputError, match="probability distribution"):
        T.TabularMDP(mdp.P * 2, mdp.r, 0.9, mdp.mu)
    with pytest.raises(mpo.InputError, match="pi0 must be a policy"):
        T.policy_mirror_descent(mdp, "l2", [0.1], pi0=np.ones((2, 2)))
    with pytest.raises(mpo.ConfigError, match="positive"):
        T.npg(mdp, [0.1, -1.0])


@pytest.mark.parametrize("bad, message", [
    (lambda pi: pi + np.array([0.75, -0.75]), "negative probability"),  # rows [1.25, -0.25] sum to 1
    (lambda pi: pi * 1.1, "sums to"),
    (lambda pi: np.where(np.arange(pi.size).reshape(pi.shape) == 0, np.nan, pi), "non-finite"),
    (lambda pi: pi[:, :1], "shape"),
])
def test_a_non_policy_is_refused_by_pmd_npg_and_evaluation(bad, message):
    mdp = T.random_mdp(3, 2, gamma=0.9, seed=0)
    pi = bad(T.uniform_policy(mdp))
    for call in (lambda: T.policy_evaluation(mdp, pi), lambda: T.visitation(mdp, pi),
                 lambda: T.policy_mirror_descent(mdp, "negentropy", [1.0], pi0=pi),
                 lambda: T.npg(mdp, [1.0], pi0=pi), lambda: T.projected_q_ascent(mdp, [1.0], pi0=pi)):
        with pytest.raises(mpo.InputError, match=message):
            call()
