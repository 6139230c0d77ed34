"""Bregman projections of mpo.rl.projections against references written from the thesis alone.

References (float64, this file only): phi, phi^-1 and h_phi of each map as the thesis writes them
(Examples 3.6-3.7, eqs. (40)-(42) with the two corrections noted at ``H_REF``), lambda by
``scipy.optimize.brentq`` on sum_a max(phi(x_a + lambda), 0) = 1, and the projection itself by
``scipy.optimize.minimize`` (SLSQP) of h(p) - <x, p> over the simplex, i.e. D_h(p, grad h*(x)) up to
a constant. The library's lambda differs from the thesis's by a documented constant only for the
negative entropy (phi = e^z there, e^(z-1) in chapter 3).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq, minimize

import mpo
from mpo.mirror_maps import MirrorMap
from mpo.rl import projections as P

# (name, params, tag): every map of mpo.mirror_maps, Tsallis on both sides of q = 1.
MAPS = [
    ("negentropy", {}, "negentropy"),
    ("l2", {}, "l2"),
    ("tsallis", {"q": 1.5}, "tsallis1.5"),
    ("tsallis", {"q": 3.0}, "tsallis3"),
    ("tsallis", {"q": 0.5}, "tsallis0.5"),
    ("sinh", {"b": 1.0}, "sinh1"),
    ("sinh", {"b": 0.2}, "sinh0.2"),
    ("tanh", {}, "tanh"),
    ("eps_negentropy", {"eps": 0.05}, "eps0.05"),
    ("logit", {}, "logit"),
]
IDS = [m[2] for m in MAPS]
ACTION_COUNTS = (2, 3, 7, 16)


# --------------------------------------------------------------------------------------------------
# Thesis formulas (float64)
# --------------------------------------------------------------------------------------------------

def phi_ref(name, prm, z):
    z = np.asarray(z, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        if name == "negentropy":
            return np.exp(z - 1.0)  # Example 3.7
        if name == "l2":
            return z  # Example 3.6
        if name == "tsallis":  # eq. (40): [sigma((q - 1) z / q)]^(1/(q - 1))
            q = prm["q"]
            base = np.maximum((q - 1.0) * z / q, 0.0)
            return base ** (1.0 / (q - 1.0))  # q < 1: 0^(negative) = inf outside the domain z < 0
        if name == "sinh":
            return prm["b"] * np.sinh(z)  # eq. (41)
        if name == "tanh":
            return np.tanh(z) / 2.0 + 0.5  # eq. (42)
        if name == "eps_negentropy":
            return np.exp(z - 1.0) - prm["eps"]
        if name == "logit":
            return 1.0 / (1.0 + np.exp(-z))
    raise AssertionError(name)


def phi_inv_ref(name, prm, p):
    """phi^-1 from the objective library's reference formulas (tests/test_reference_formulas.py), plus
    chapter 3's constant +1 for the negative entropy (phi = e^(x - 1))."""
    from test_reference_formulas import mirror

    p = np.asarray(p, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        if name == "negentropy":
            return mirror("log", p) + 1.0
        return mirror({"name": name, **prm}, p)


def _xlogx(p):
    return np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)


def h_ref(name, prm, p):
    """h_phi(p) per coordinate, up to a constant. Two thesis formulas are corrected so that
    grad h = phi^-1 (test_h_is_the_antiderivative_of_phi_inv checks both versions):
    (40) writes log_q(y) = -y^(q-1)/(q-1), whose h is concave for q > 1; int phi^-1 = p^q/(q-1).
    (42) writes (1/2) log p(1-p); the antiderivative of artanh(2p - 1) has (1/4) log p(1-p)."""
    p = np.asarray(p, dtype=np.float64)
    if name == "negentropy":
        return _xlogx(p)
    if name == "l2":
        return 0.5 * p**2
    if name == "tsallis":
        return p ** prm["q"] / (prm["q"] - 1.0)
    if name == "sinh":
        b = prm["b"]
        return p * np.arcsinh(p / b) - np.sqrt(p**2 + b**2)
    if name == "tanh":
        # artanh(2p - 1) evaluated as (log p - log(1 - p))/2: 2p - 1 loses the digits of a tiny p
        with np.errstate(divide="ignore", invalid="ignore"):
            lp, l1mp = np.log(p), np.log1p(-p)
            t = 0.5 * (2 * p - 1) * 0.5 * (lp - l1mp) + 0.25 * (lp + l1mp)
        return np.where((p > 0) & (p < 1), t, 0.5 * math.log(2.0))  # the limit at 0 and 1
    if name == "eps_negentropy":
        return _xlogx(p + prm["eps"])
    if name == "logit":
        return _xlogx(p) + _xlogx(1.0 - p)
    raise AssertionError(name)


def lam_offset(name):
    """lambda_library - lambda_thesis = phi^-1_library - phi^-1_thesis: the library's negative entropy
    is phi = e^z (ch. 4, L10288), chapter 3's e^(z - 1)."""
    return -1.0 if name == "negentropy" else 0.0


def ref_projection(name, prm, x):
    """(pi, lambda) by brentq on Algorithm 3's bracket (tanh/logit: phi < 1, so the top two at 1/2)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    xs = np.sort(x)[::-1]
    lo = phi_inv_ref(name, prm, 1.0 / n) - xs[0]
    top = phi_inv_ref(name, prm, 1.0)
    hi = top - xs[0] if np.isfinite(top) else phi_inv_ref(name, prm, 0.5) - xs[1]

    def g(lam):
        return np.maximum(phi_ref(name, prm, x + lam), 0.0).sum() - 1.0

    if g(lo) >= 0:
        lam = lo
    elif g(hi) <= 0:  # the top action alone at probability 1, up to rounding
        lam = hi
    else:
        lam = brentq(g, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=500)
    return np.maximum(phi_ref(name, prm, x + lam), 0.0), lam


def slsqp_projection(name, prm, x):
    """argmin_{p in simplex} sum h(p) - <x, p> by SLSQP, best of two starts (uniform, softmax(x)),
    the result rescaled onto sum p = 1 (SLSQP meets the constraint to ~1e-11 only)."""
    n = x.size
    interior = name in ("negentropy", "tanh", "logit") or (name == "tsallis" and prm["q"] < 1)
    low = 1e-14 if interior else 0.0  # maps whose gradient is -inf at 0 never put mass 0

    def f(p):
        return float(h_ref(name, prm, p).sum() - x @ p)

    def jac(p):
        return phi_inv_ref(name, prm, p) - x

    best = None
    for start in (np.full(n, 1.0 / n), np.exp(x - x.max()) / np.exp(x - x.max()).sum()):
        res = minimize(f, np.clip(start, 1e-6, 1.0), jac=jac, method="SLSQP", bounds=[(low, 1.0)] * n,
                       constraints=[{"type": "eq", "fun": lambda p: p.sum() - 1.0, "jac": lambda p: np.ones(n)}],
                       options={"ftol": 1e-15, "maxiter": 1000})
        p = np.clip(res.x, low, 1.0)
        p = p / p.sum()
        if best is None or f(p) < f(best):
            best = p
    return best, f


def random_inputs(seed, n, rows=6, scale=2.0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(rows, n)) * scale * rng.uniform(0.2, 1.5, size=(rows, 1))


# --------------------------------------------------------------------------------------------------
# Definitions: one phi^-1 shared with mpo.mirror_maps, phi its inverse, h its antiderivative
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name,prm,tag", MAPS, ids=IDS)
def test_phi_inv_is_the_objective_library_map_and_phi_inverts_it(name, prm, tag):
    pot = P.potential(name, **prm)
    p = np.linspace(1e-3, 0.99, 97)
    u = pot.phi_inv(p)
    np.testing.assert_allclose(u, MirrorMap(pot.name, prm)(np, np.log(p)), rtol=1e-12, atol=1e-12)  # shared
    np.testing.assert_allclose(u - phi_inv_ref(name, prm, p), lam_offset(name), atol=1e-12)  # thesis, + constant
    np.testing.assert_allclose(pot.policy(u), p, rtol=1e-12, atol=1e-14)
    assert pot.phi_inv_at([0.0])[0] == pytest.approx(pot.phi_inv_zero) or pot.phi_inv_zero == -math.inf
    # omega-potential: increasing, with phi^-1(0) where the policy reaches 0
    z = np.linspace(-6, 0.5 if (name == "tsallis" and prm["q"] < 1) else 3, 200)
    z = z[z < -1e-3] if (name == "tsallis" and prm["q"] < 1) else z
    f = pot.phi(z)
    assert np.all(np.diff(f) >= 0) and np.all(np.diff(f[z > pot.phi_inv_zero]) > 0)
    if pot.exact_zeros:
        assert pot.policy(np.array([pot.phi_inv_zero - 1e-3]))[0] == 0.0
        assert pot.policy(np.array([pot.phi_inv_zero + 1e-3]))[0] > 0.0


@pytest.mark.parametrize("name,prm,tag", MAPS, ids=IDS)
def test_h_is_the_antiderivative_of_phi_inv(name, prm, tag):
    pot = P.potential(name, **prm)
    p = np.linspace(0.02, 0.97, 40)[:, None]
    d = 1e-6
    lib = (pot.h(p + d) - pot.h(p - d)) / (2 * d)
    ref = (h_ref(name, prm, p + d) - h_ref(name, prm, p - d))[:, 0] / (2 * d)
    np.testing.assert_allclose(lib, pot.phi_inv(p)[:, 0], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ref, phi_inv_ref(name, prm, p)[:, 0], rtol=1e-6, atol=1e-6)


def test_thesis_formulas_40_and_42_as_printed_are_not_antiderivatives():
    """The two corrections in h_ref are needed: the printed (40) and (42) have other gradients."""
    p, d, q = np.linspace(0.05, 0.95, 19), 1e-6, 1.5
    tsallis_printed = lambda p: p * (-(p ** (q - 1)) / (q - 1))  # noqa: E731
    grad = (tsallis_printed(p + d) - tsallis_printed(p - d)) / (2 * d)
    assert np.max(np.abs(grad - phi_inv_ref("tsallis", {"q": q}, p))) > 1.0
    tanh_printed = lambda p: 0.5 * (2 * p - 1) * np.arctanh(2 * p - 1) + 0.5 * np.log(p * (1 - p))  # noqa: E731
    grad = (tanh_printed(p + d) - tanh_printed(p - d)) / (2 * d)
    assert np.max(np.abs(grad - np.arctanh(2 * p - 1))) > 1.0


def test_bregman_divergence_is_kl_and_half_squared_distance():
    rng = np.random.default_rng(3)
    p, q = rng.dirichlet(np.ones(5), size=4), rng.dirichlet(np.ones(5), size=4)
    np.testing.assert_allclose(P.bregman_divergence(p, q, "negentropy"), (p * np.log(p / q)).sum(-1), rtol=1e-12)
    np.testing.assert_allclose(P.bregman_divergence(p, q, "l2"), 0.5 * ((p - q) ** 2).sum(-1), rtol=1e-12)
    for name, prm, _ in MAPS:
        assert np.all(P.bregman_divergence(p, q, P.potential(name, **prm)) > 0)
        np.testing.assert_allclose(P.bregman_divergence(p, p, P.potential(name, **prm)), 0.0, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Projections against the references (NumPy float64)
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name,prm,tag", MAPS, ids=IDS)
@pytest.mark.parametrize("n", ACTION_COUNTS)
def test_projection_matches_brentq_reference_and_kkt(name, prm, tag, n):
    pot = P.potential(name, **prm)
    x = random_inputs(seed=n * 31 + len(tag), n=n)
    for method in ("auto", "bisection"):
        out = P.project(x, pot, method=method)
        assert out.pi.shape == x.shape and out.lam.shape == x.shape[:-1]
        for row, pi, lam in zip(x, out.pi, out.lam):
            ref_pi, ref_lam = ref_projection(name, prm, row)
            np.testing.assert_allclose(pi, ref_pi, rtol=0, atol=1e-10, err_msg=f"{tag} {method} x={row}")
            assert lam == pytest.approx(ref_lam + lam_offset(name), abs=1e-9 * (1 + abs(ref_lam)))
        # KKT: pi >= 0, sum 1, phi^-1(pi_a) - x_a = lambda on the support, >= lambda on zeros
        assert np.all(out.pi >= 0)
        np.testing.assert_allclose(out.pi.sum(-1), 1.0, atol=1e-12)
        g = phi_inv_ref(name, prm, out.pi) - x - (out.lam - lam_offset(name))[:, None]
        support = out.pi > 1e-6
        assert np.max(np.abs(g[support])) < 1e-8
        zeros = out.pi == 0
        assert np.all(g[zeros] >= -1e-9)
        # pi = sigma(phi(x + lambda)) exactly (no renormalisation) and log_pi its log
        np.testing.assert_array_equal(out.pi, pot.policy(x + out.lam[:, None]))
        np.testing.assert_allclose(np.exp(out.log_pi), out.pi, rtol=1e-12, atol=0)


@pytest.mark.parametrize("name,prm,tag", MAPS, ids=IDS)
def test_projection_minimises_the_bregman_objective(name, prm, tag):
    """Optimality without the sigma(phi(x + lambda)) characterisation: SLSQP on h(p) - <x, p>."""
    pot = P.potential(name, **prm)
    for seed, n in ((1, 3), (2, 5), (3, 8)):
        for row in random_inputs(seed, n, rows=3, scale=1.5):
            pi = P.project(row, pot).pi
            p_opt, f = slsqp_projection(name, prm, row)
            assert f(pi) <= f(p_opt) + 1e-10, f"{tag}: projection {pi} worse than SLSQP {p_opt}"
            np.testing.assert_allclose(pi, p_opt, atol=2e-4)


def test_negentropy_is_softmax_and_l2_zeros_are_exact():
    from scipy.special import softmax

    x = random_inputs(5, 9, rows=10, scale=4.0)
    np.testing.assert_allclose(P.project(x, "negentropy").pi, softmax(x, axis=-1), rtol=1e-13)
    np.testing.assert_allclose(P.project(x, "negentropy", method="bisection").pi, softmax(x, axis=-1), rtol=1e-9)
    for limit in ({"name": "tsallis", "q": 1.0}, {"name": "eps_negentropy", "eps": 0.0}):  # both are e^z up to a shift
        np.testing.assert_allclose(P.project(x, limit).pi, softmax(x, axis=-1), rtol=1e-12)
    out = P.project(x, "l2")
    assert np.sum(out.pi == 0) > 10  # the test exercises the boundary


def test_extreme_inputs_never_give_nan():
    rows = np.array([[1e4, -1e4, 0.0, 3.0], [-50.0, -50.0, -50.0, -50.0], [0.0, 0.0, 0.0, 300.0],
                     [1e-9, 0.0, -1e-9, 2e-9], [-np.inf, 0.3, -np.inf, 0.1]])
    for name, prm, tag in MAPS:
        pot = P.potential(name, **prm)
        for method in ("auto", "bisection"):
            out = P.project(rows, pot, method=method)
            assert not np.any(np.isnan(out.pi)) and not np.any(np.isnan(out.log_pi)), tag
            np.testing.assert_allclose(out.pi.sum(-1), 1.0, atol=1e-9, err_msg=tag)
            assert np.all(out.pi[out.log_pi == -np.inf] == 0), tag
            if pot.exact_zeros:  # -inf exactly at the zeros; elsewhere log_pi keeps an underflowed pi's log
                assert np.all((out.log_pi == -np.inf) == (out.pi == 0)), tag
            else:
                assert np.all(np.isfinite(out.log_pi[:-1])), tag
            assert np.all(out.pi[-1, [0, 2]] == 0), tag  # -inf entries are forbidden actions


def test_batched_over_states_and_one_action():
    x = random_inputs(7, 5, rows=12).reshape(3, 4, 5)
    for name, prm, _ in MAPS:
        pot = P.potential(name, **prm)
        out = P.project(x, pot)
        flat = P.project(x.reshape(12, 5), pot)
        np.testing.assert_array_equal(out.pi.reshape(12, 5), flat.pi)
        assert out.lam.shape == (3, 4)
        one = P.project(np.array([[0.3], [-2.0]]), pot, method="bisection")
        np.testing.assert_array_equal(one.pi, 1.0)


def test_mirror_coordinates_are_grad_h_of_the_projection():
    """max(x + lambda, phi^-1(0)) = phi^-1(pi) (App. C.2), including exact zeros."""
    for name, prm, tag in MAPS:
        pot = P.potential(name, **prm)
        x = random_inputs(11, 6, rows=8)
        out = P.project(x, pot)
        y = P.mirror_coordinates(x, out.lam, pot)
        inside = out.pi > 1e-6
        np.testing.assert_allclose(y[inside], pot.phi_inv(out.pi)[inside], atol=1e-8, err_msg=tag)
        if pot.exact_zeros:
            assert np.all(y[out.pi == 0] == pot.phi_inv_zero)


# --------------------------------------------------------------------------------------------------
# JAX: jit, vmap, float32, optax, sampling
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name,prm,tag", [m for m in MAPS if m[2] not in ("tsallis3", "sinh0.2")],
                         ids=[m[2] for m in MAPS if m[2] not in ("tsallis3", "sinh0.2")])
def test_jax_jit_and_vmap_float32(name, prm, tag):
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    pot = P.potential(name, **prm)
    x = random_inputs(13, 6, rows=32)
    ref = P.project(x.astype(np.float32).astype(np.float64), pot)  # float64 on the same inputs
    xj = jnp.asarray(x, dtype=jnp.float32)
    # the potential is hashable, so it can be a static argument of jit
    jit_out = jax.jit(P.project, static_argnums=1)(xj, pot)
    vmap_out = jax.jit(jax.vmap(lambda row: P.project(row, pot)))(xj)
    for out in (jit_out, vmap_out):
        assert out.pi.dtype == jnp.float32
        np.testing.assert_allclose(np.asarray(out.pi), ref.pi, atol=2e-6, err_msg=tag)
        np.testing.assert_allclose(np.asarray(out.pi).sum(-1), 1.0, atol=2e-6)
        assert not np.any(np.isnan(np.asarray(out.log_pi)))
    np.testing.assert_allclose(np.asarray(vmap_out.lam), np.asarray(jit_out.lam), rtol=1e-6, atol=1e-6)


def test_jax_float64_equals_numpy(jax_x64):
    jax = jax_x64
    import jax.numpy as jnp

    x = random_inputs(17, 7, rows=10)
    for name, prm, tag in MAPS:
        pot = P.potential(name, **prm)
        methods = ("auto", "bisection") if pot.exact_method else ("auto",)  # auto is bisection otherwise
        got = jax.jit(lambda v: [P.project(v, pot, method=m) for m in methods])(jnp.asarray(x))
        for method, out in zip(methods, got):
            want = P.project(x, pot, method=method)
            np.testing.assert_allclose(np.asarray(out.pi), want.pi, rtol=0, atol=1e-13, err_msg=f"{tag} {method}")


def test_l2_equals_optax_projection_simplex_vmapped():
    jax = pytest.importorskip("jax")
    optax = pytest.importorskip("optax")
    import jax.numpy as jnp

    x = jnp.asarray(random_inputs(19, 10, rows=50, scale=1.0), dtype=jnp.float32)
    want = jax.vmap(optax.projections.projection_simplex)(x)
    got = jax.jit(lambda v: P.project(v, "l2"))(x)
    np.testing.assert_allclose(np.asarray(got.pi), np.asarray(want), atol=1e-6)
    # optax without vmap flattens the whole batch into one simplex: a different thing
    assert abs(float(optax.projections.projection_simplex(x).sum()) - 1.0) < 1e-5


def test_negentropy_equals_jax_softmax_float32():
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    x = jnp.asarray(random_inputs(23, 12, rows=20, scale=5.0), dtype=jnp.float32)
    out = jax.jit(lambda v: P.project(v, "negentropy"))(x)
    np.testing.assert_allclose(np.asarray(out.pi), np.asarray(jax.nn.softmax(x)), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(out.log_pi), np.asarray(jax.nn.log_softmax(x)), atol=1e-5)


def test_categorical_sampling_with_minus_inf_log_probs():
    """Exact zeros give log_pi = -inf; jax.random.categorical never draws them and matches pi."""
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    x = jnp.asarray([[1.0, 0.8, -1.0, 0.95, -3.0]], dtype=jnp.float32)
    out = P.project(x, "l2")
    pi = np.asarray(out.pi)[0]
    assert np.sum(pi == 0) == 2 and np.all(np.isneginf(np.asarray(out.log_pi)[0][pi == 0]))
    draws = np.asarray(jax.random.categorical(jax.random.key(0), out.log_pi[0], shape=(20000,)))
    freq = np.bincount(draws, minlength=5) / draws.size
    assert np.all(freq[pi == 0] == 0)
    np.testing.assert_allclose(freq, pi, atol=0.015)


def test_bisection_iteration_count():
    """Float32 (NumPy float32 arithmetic, so no compilation per count): the sum's error stops
    improving by the default count of 32 halvings, and 8 are far from enough."""
    x = random_inputs(29, 7, rows=500, scale=1.0).astype(np.float32)
    assert P.BISECTION_ITERS[4] == 32 and P.BISECTION_ITERS[8] == 61
    for name, prm in (("tsallis", {"q": 1.5}), ("sinh", {"b": 1.0}), ("tanh", {}), ("negentropy", {})):
        pot = P.potential(name, **prm)
        err = {}
        for n in (8, 24, 32, 96):
            out = P.project_bisection(x, pot, n)
            assert out.pi.dtype == np.float32
            err[n] = float(np.max(np.abs(out.pi.astype(np.float64).sum(-1) - 1.0)))
        assert err[32] <= 1e-6 and err[96] == pytest.approx(err[32], abs=1e-7), (name, err)
        assert err[8] > 30 * err[32], (name, err)
    assert P.project(x, "tanh").pi.dtype == np.float32


# --------------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------------

def test_errors_name_the_bad_value_and_the_fix():
    with pytest.raises(mpo.ConfigError, match="unknown omega-potential 'tsalis'.*Did you mean 'tsallis'"):
        P.potential("tsalis")
    with pytest.raises(mpo.ConfigError, match="q must be > 0"):
        P.potential("tsallis", q=-1.0)
    with pytest.raises(mpo.ConfigError, match="no exact projection.*bisection"):
        P.project(np.zeros(3), "sinh", method="exact")
    with pytest.raises(mpo.ConfigError, match="unknown projection method"):
        P.project(np.zeros(3), "l2", method="newton")
    with pytest.raises(mpo.ConfigError, match="n_iter"):
        P.project(np.zeros(3), "sinh", n_iter=-2)
    with pytest.raises(mpo.InputError, match="real floating"):
        P.project(np.arange(3), "l2")
    assert P.as_potential({"name": "tsallis", "q": 1.5}) == P.potential("tsallis", q=1.5)
    assert hash(P.as_potential("negentropy")) == hash(P.potential("log"))


@pytest.mark.parametrize("x, message", [
    (np.array([[0.2, np.nan, 0.1]]), "nan at index"),
    (np.array([[0.2, np.inf, 0.1]]), "inf at index"),
    (np.array([[0.2, 0.1], [-np.inf, -np.inf]]), r"row \(1,\) forbids every action"),
])
def test_nan_infinity_or_no_allowed_action_is_refused(x, message):
    for name, prm, tag in MAPS:  # unchecked, Tsallis q > 1 returned all zeros for these
        for method in ("auto", "bisection"):
            with pytest.raises(mpo.InputError, match=message):
                P.project(x, P.potential(name, **prm), method=method)
