"""Decentralized NPG (mpo.rl.dnpg, mpo.rl.checks): the policy class, the exact and sampled algorithms, the checks."""

import math

import numpy as np
import pytest

from mpo.rl import checks, dnpg, networked as nw


def _log_pi(pc, theta, s, a):
    pos = dnpg.positions(pc, s)
    logits = dnpg.local_logits(pc, theta, pos)
    z = logits - logits.max(-1, keepdims=True)
    logp = z - np.log(np.exp(z).sum(-1, keepdims=True))
    return logp[np.arange(len(a)), a]


@pytest.mark.parametrize("radius,alphas", [(0, None), (1, [0.7, 1.3]), (2, [1.0, 0.5, 0.25])])
def test_features_are_the_score_of_the_policy(radius, alphas):
    mdp = nw.make_networked_mdp(nw.grid(2, 3), n_states=2, n_actions=3, seed=0)  # unequal degrees: padding
    pc = dnpg.policy_class(mdp, radius, alphas)
    rng = np.random.default_rng(radius)
    theta = rng.normal(size=(mdp.n_agents, pc.dim))
    for _ in range(3):
        s = rng.integers(0, 2, 6)
        a = rng.integers(0, 3, 6)
        pos = dnpg.positions(pc, s)
        probs = dnpg.softmax(dnpg.local_logits(pc, theta, pos))
        phi = dnpg.dense_features(pc, pos, probs, a)  # (K, dim)
        eps = 1e-6
        for k in range(mdp.n_agents):
            grad = np.zeros(pc.dim)
            for i in range(pc.dim):
                up, down = theta.copy(), theta.copy()
                up[k, i] += eps
                down[k, i] -= eps
                grad[i] = (_log_pi(pc, up, s, a)[k] - _log_pi(pc, down, s, a)[k]) / (2 * eps)
            np.testing.assert_allclose(phi[k], grad, atol=1e-7)
        w = rng.normal(size=(mdp.n_agents, pc.dim))
        np.testing.assert_allclose(dnpg.feature_dot(pc, w, pos, probs, a), (phi * w).sum(-1), atol=1e-12)
        assert (np.linalg.norm(phi, axis=1) <= pc.feature_bound + 1e-12).all()


def test_policy_reads_only_its_neighbourhood():
    mdp = nw.make_networked_mdp(nw.ring(7), seed=1)
    pc = dnpg.policy_class(mdp, 1)
    theta = np.random.default_rng(0).normal(size=(7, pc.dim))
    s = np.zeros(7, int)
    base = dnpg.local_logits(pc, theta, dnpg.positions(pc, s))
    far = s.copy()
    far[3] = 1  # distance 3 from agent 0: agent 0's policy must not change (Assumption 4.3)
    moved = dnpg.local_logits(pc, theta, dnpg.positions(pc, far))
    np.testing.assert_array_equal(base[0], moved[0])
    assert not np.allclose(base[3], moved[3])


def test_positions_agree_in_numpy_and_jax():
    jnp = pytest.importorskip("jax.numpy")
    mdp = nw.make_networked_mdp(nw.grid(2, 3), seed=0)
    pc = dnpg.policy_class(mdp, 2)
    s = np.random.default_rng(0).integers(0, 2, (5, 6))
    np.testing.assert_array_equal(dnpg.positions(pc, s), np.asarray(dnpg.positions(pc, jnp.asarray(s), jnp)))


def test_single_agent_exact_step_is_softmax_npg():
    """With one agent and W = inf, one exact step is Agarwal et al.'s tabular NPG:
    pi_{t+1}(a|s) proportional to pi_t(a|s) exp(eta / (1 - gamma) A(s, a))."""
    mdp = nw.make_networked_mdp(nw.ring(1), n_states=4, n_actions=3, gamma=0.8, seed=2)
    model = nw.GlobalModel(mdp)
    pc = dnpg.policy_class(mdp, 0)
    theta = np.random.default_rng(1).normal(size=(1, pc.dim))
    probs = dnpg.softmax(dnpg.local_logits(pc, theta, dnpg.positions(pc, model.states)))[:, 0]
    ev = model.evaluate(probs)
    adv = ev["q"][:, :, 0] - ev["v"][:, :1]
    eta = 0.3
    expected = probs * np.exp(eta / (1 - mdp.gamma) * adv)
    expected /= expected.sum(1, keepdims=True)
    new, info = dnpg.exact_iteration(model, pc, theta, eta, math.inf)
    got = dnpg.softmax(dnpg.local_logits(pc, new, dnpg.positions(pc, model.states)))[:, 0]
    np.testing.assert_allclose(got, expected, atol=1e-10)
    assert info["fit_error"] < 1e-20  # tabular: the advantage is representable exactly


def test_ball_constrained_least_squares():
    from scipy.optimize import minimize

    rng = np.random.default_rng(0)
    x = rng.normal(size=(30, 6))
    sigma, b = x.T @ x / 30, x.T @ rng.normal(size=30) / 30 * 5
    for radius in (0.3, 1.0, 100.0):
        w = dnpg.solve_ball_least_squares(sigma, b, radius)
        ref = minimize(lambda v: v @ sigma @ v - 2 * b @ v, np.zeros(6), jac=lambda v: 2 * sigma @ v - 2 * b,
                       constraints=[{"type": "ineq", "fun": lambda v: radius**2 - v @ v}], method="SLSQP",
                       options={"ftol": 1e-14, "maxiter": 500}).x
        assert np.linalg.norm(w) <= radius * (1 + 1e-9)
        assert w @ sigma @ w - 2 * b @ w <= ref @ sigma @ ref - 2 * b @ ref + 1e-9
        np.testing.assert_allclose(w, ref, atol=1e-5)


def test_exact_algorithm_improves_and_radius_helps():
    mdp = nw.make_networked_mdp(nw.ring(6), kappa=0.1, gamma=0.9, seed=0, concentration=5.0)
    model = nw.GlobalModel(mdp)
    v_star = model.optimal_value()
    gaps = {}
    for r in (0, 1):
        _, curve = checks.run_exact(model, dnpg.policy_class(mdp, r), 100, 1.0, math.inf)
        values = [c["value"] for c in curve]
        assert values[-1] > values[0] + 0.5
        assert values[-1] <= v_star + 1e-12
        gaps[r] = v_star - values[-1]
    assert gaps[1] < gaps[0] / 10  # the neighbours' states matter to the optimal policy here


def test_independent_agents_are_independent_npg_runs():
    mdp = nw.make_networked_mdp(nw.ring(3), kappa=0.0, seed=1)
    out = checks.independence(mdp, 5, 1.0, math.inf)
    assert out["max_parameter_difference"] < 1e-10
    assert out["value_difference"] < 1e-10
    # and the check can fail: with coupling the agents' runs are not separable
    coupled = nw.make_networked_mdp(nw.ring(3), kappa=0.5, seed=1, concentration=0.5)
    theta, _ = checks.run_exact(nw.GlobalModel(coupled), dnpg.policy_class(coupled, 0), 5, 1.0, math.inf)
    one = checks.single_agent(nw.NetworkedMDP(coupled.graph, coupled.kernel, coupled.reward, 0.0, coupled.gamma,
                                              coupled.initial), 0)
    th1, _ = checks.run_exact(nw.GlobalModel(one), dnpg.policy_class(one, 0), 5, 1.0, math.inf)
    assert np.abs(th1[0] - theta[0]).max() > 1e-3


@pytest.mark.slow
def test_sampler_draws_d_and_unbiased_advantages():
    """Algorithm 2: (s, a) ~ d^pi_nu, and E[A_hat_k | s, a] = A_k(s, a) (z-scores of the cell means)."""
    jax = pytest.importorskip("jax")
    mdp = nw.make_networked_mdp(nw.ring(2), kappa=0.3, gamma=0.7, seed=0, concentration=2.0)
    model = nw.GlobalModel(mdp)
    pc = dnpg.policy_class(mdp, 1)
    theta = np.random.default_rng(0).normal(size=(2, pc.dim))
    probs = dnpg.softmax(dnpg.local_logits(pc, theta, dnpg.positions(pc, model.states)))
    ev = model.evaluate(model.joint_policy(probs))
    adv_true = ev["q"] - ev["v"][:, None, :]
    n = 200_000
    sample = jax.jit(dnpg.make_sampler(mdp, pc), static_argnums=2)
    s, a, adv = (np.asarray(x) for x in sample(jax.random.key(0), jax.numpy.asarray(theta, "float32"), n))
    si, ai = np.ravel_multi_index(s.T, (2, 2)), np.ravel_multi_index(a.T, (2, 2))
    count = np.zeros((4, 4))
    np.add.at(count, (si, ai), 1)
    freq = count / n
    assert np.abs(freq - ev["d"]).max() < 5 * np.sqrt(ev["d"].max() / n)
    total, sq = np.zeros((4, 4, 2)), np.zeros((4, 4, 2))
    np.add.at(total, (si, ai), adv)
    np.add.at(sq, (si, ai), adv**2)
    mean = total / count[..., None]
    se = np.sqrt((sq / count[..., None] - mean**2) / count[..., None])
    z = (mean - adv_true) / se
    assert np.abs(z).max() < 4.5
    assert abs(z.mean()) < 0.6  # 32 correlated cells
    assert np.abs(adv_true).max() > 0.05  # the advantages are far from 0, so the z-scores have something to see


@pytest.mark.slow
def test_sampled_algorithm_improves_deterministically():
    pytest.importorskip("jax")
    mdp = nw.make_networked_mdp(nw.ring(4), kappa=0.1, gamma=0.9, seed=0, concentration=5.0)
    model = nw.GlobalModel(mdp)
    pc = dnpg.policy_class(mdp, 1)
    value = lambda th: dnpg.exact_value(model, pc, th)  # noqa: E731
    theta, curve, timing = checks.run_sampled(mdp, pc, 6, 1.0, 10.0, 4000, seed=3, value_of=value)
    assert curve[-1]["value"] > curve[0]["value"] + 0.3
    assert timing["sgd_step"] == pytest.approx(dnpg.corollary_step_size(10.0, pc.feature_bound, 0.9, 4000))
    again, _, _ = checks.run_sampled(mdp, pc, 6, 1.0, 10.0, 4000, seed=3)
    np.testing.assert_array_equal(theta, again)
    # centralized NPG runs on the same sampler
    _, ccurve, _ = checks.run_sampled(mdp, pc, 2, 1.0, 10.0, 500, seed=3, centralized=True, value_of=value)
    assert all(math.isfinite(c["value"]) for c in ccurve)


def test_matched_samples_equalise_the_corollary_bound():
    b, w, g = 2.0, 10.0, 0.9
    for k in (1, 4, 16):
        n = checks.matched_samples(k, 1000, w, b, g)
        bound = dnpg.statistical_error_bound(math.sqrt(k) * w, math.sqrt(k) * b, g, n)
        assert bound <= dnpg.statistical_error_bound(w, b, g, 1000) * (1 + 1e-9)
        assert dnpg.statistical_error_bound(math.sqrt(k) * w, math.sqrt(k) * b, g, n - 1) > \
            dnpg.statistical_error_bound(w, b, g, 1000) or k == 1
    assert checks.matched_samples(1, 1000, w, b, g) == 1000


def test_policy_xi_is_zero_beyond_the_policy_radius():
    mdp = nw.make_networked_mdp(nw.ring(5), seed=0)
    model = nw.GlobalModel(mdp)
    pc = dnpg.policy_class(mdp, 1)
    theta = np.random.default_rng(0).normal(size=(5, pc.dim))
    assert checks.policy_xi(model, pc, theta, 0.5) > 0  # r = 0 is inside its radius: the neighbours move it
    pc0 = dnpg.policy_class(mdp, 0)
    assert checks.policy_xi(model, pc0, np.random.default_rng(0).normal(size=(5, pc0.dim)), 0.5) == 0.0
