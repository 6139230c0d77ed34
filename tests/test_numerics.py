"""Finite losses and gradients in float32 at trajectory scale, and with positive log-densities."""

import itertools

import numpy as np
import pytest

import mpo
from conftest import SAMPLE_HP

torch = pytest.importorskip("torch")

MAP_VARIANTS = [
    "log", "logit", "l2", {"name": "tsallis", "q": 2.0}, {"name": "tsallis", "q": 0.5}, {"name": "sinh", "b": 0.5},
    "tanh", {"name": "eps_negentropy", "eps": 0.01},
]


def _theta_noise(obj, seed=0, scale=0.3):
    theta = mpo.flat_params(obj)
    return mpo.with_flat_params(obj, theta + scale * np.random.default_rng(seed).normal(size=theta.shape))


def all_objectives():
    objs = {name: mpo.objective(name, **SAMPLE_HP[name]) for name in mpo.list_objectives()}
    for m in MAP_VARIANTS:
        key = m if isinstance(m, str) else f"{m['name']}{m.get('q', m.get('b', m.get('eps', '')))}"
        objs[f"mpo_2s[{key}]"] = mpo.objective("mpo_2s", phi_inv=m)
        objs[f"mpo_1s[psi={key},phi_inv={key}]"] = mpo.objective("mpo_1s", psi=m, phi_inv=m)
        objs[f"mpo_1s[{key},squash]"] = mpo.objective("mpo_1s", phi_inv=m, squash_density=True)
    objs["orpo[squash]"] = mpo.objective("orpo", squash_density=True)
    objs["learned_orpo"] = _theta_noise(mpo.learned_objective("orpo", lam=0.5))
    objs["learned_dpo_normalised"] = _theta_noise(mpo.learned_objective("dpo", logp_norm=(-3000.0, 1000.0)))
    objs["learned_ta_mpo"] = _theta_noise(mpo.learned_objective("ta_mpo"))
    return objs


OBJS = all_objectives()

# Log-likelihoods of 1000-step trajectories reach -1e4; a sequence of probability one gives 0 exactly;
# continuous actions give positive log-densities.
EDGE = np.array([-1e4, -5e3, -1000.0, -88.0, -30.0, -1.0, -1e-3, -1e-7, -1e-30, 0.0])
POSITIVE = np.array([1e-7, 0.5, 3.0, 100.0, 5e3])


def _grid(values):
    pairs = np.array(list(itertools.product(values, values)), dtype=np.float32).T
    n = pairs.shape[1]
    return pairs[0], pairs[1], n


@pytest.mark.parametrize("values", [EDGE, POSITIVE, np.concatenate([EDGE, POSITIVE])], ids=["negative", "positive", "mixed"])
@pytest.mark.parametrize("name", list(OBJS))
def test_float32_losses_and_gradients_are_finite_torch(name, values):
    obj = OBJS[name]
    lw, ll, n = _grid(values)
    lw_t, ll_t = torch.tensor(lw, requires_grad=True), torch.tensor(ll, requires_grad=True)
    ref = torch.tensor(np.roll(lw, 3))
    lens = torch.full((n,), 1000.0)
    batch = mpo.PairBatch(lw_t, ll_t, ref, torch.tensor(np.roll(ll, 5)), lens, lens, 0.6)
    loss = obj(batch)
    assert loss.dtype == torch.float32 and loss.shape == (n,)
    assert torch.isfinite(loss).all(), f"non-finite loss at {[(a, b) for a, b, f in zip(lw, ll, torch.isfinite(loss)) if not f][:3]}"
    gw, gl = torch.autograd.grad(loss.sum(), [lw_t, ll_t], allow_unused=True)
    for g in (gw, gl):
        assert g is None or torch.isfinite(g).all()


@pytest.mark.parametrize("name", ["dpo", "orpo", "simpo", "mpo_1s[logit,squash]", "learned_orpo", "ta_mpo",
                                  "mpo_2s[tsallis0.5]"])
def test_float32_gradients_are_finite_jax(name):
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    obj = OBJS[name]
    lw, ll, n = _grid(np.concatenate([EDGE, POSITIVE]))
    lens = jnp.full((n,), 1000.0, dtype=jnp.float32)
    ref = jnp.asarray(np.roll(lw, 3))

    def total(a, b):
        return obj(mpo.PairBatch(a, b, ref, ref, lens, lens, 0.6)).sum()

    value, grads = jax.jit(jax.value_and_grad(total, argnums=(0, 1)))(jnp.asarray(lw), jnp.asarray(ll))
    assert np.isfinite(float(value))
    assert all(np.all(np.isfinite(np.asarray(g))) for g in grads)


def test_odds_at_trajectory_scale_are_exact_in_log_space():
    """p = e^-3000 underflows; the log-odds ratio must still be lw - ll, not NaN or 0."""
    lw, ll = np.array([-3000.0, -1e4]), np.array([-3010.0, -1e4 + 2.5])
    terms = mpo.objective("orpo").terms(mpo.PairBatch(lw.astype(np.float32), ll.astype(np.float32)))
    np.testing.assert_allclose(terms["log_odds_ratio"], lw - ll, rtol=1e-6)
    lo = mpo.objective("mpo_1s", phi_inv="logit", g="identity", lam=1.0).terms(mpo.PairBatch(lw, ll))["po"]
    np.testing.assert_allclose(lo, -(lw - ll), rtol=1e-12)


def test_positive_log_density_clip_and_squash():
    """Density above 1: by default the probability-domain term saturates; squash keeps it increasing."""
    lw = torch.tensor([2.0, 50.0], requires_grad=True)
    ll = torch.tensor([-1.0, -1.0])
    po_clip = mpo.objective("orpo", lam=1.0).terms(mpo.PairBatch(lw, ll))["po"]
    (g_clip,) = torch.autograd.grad(po_clip.sum(), [lw])
    assert torch.all(g_clip == 0)  # clipped at LOGP_MAX: no push from the odds term
    po_sq = mpo.objective("orpo", lam=1.0, squash_density=True).terms(mpo.PairBatch(lw, ll))["po"]
    (g_sq,) = torch.autograd.grad(po_sq.sum(), [lw])
    assert torch.all(g_sq < 0) and torch.all(torch.isfinite(g_sq))
    # squash leaves long-trajectory log-likelihoods unchanged (up to e^l)
    far = mpo.PairBatch(torch.tensor([-500.0]), torch.tensor([-520.0]))
    a = mpo.objective("orpo", lam=1.0)(far)
    b = mpo.objective("orpo", lam=1.0, squash_density=True)(far)
    assert torch.allclose(a, b, rtol=1e-6)


def test_log1mexp_precision():
    from mpo.numerics import log1mexp, namespace

    l = np.array([-1e-20, -1e-10, -1e-3, -0.5, -0.7, -1.0, -20.0, -800.0])
    got = log1mexp(namespace(l), l)
    clipped = np.minimum(l, -1e-6)  # LOGP_MAX
    expect = np.array([np.log(-np.expm1(x)) if x > -0.69 else np.log1p(-np.exp(x)) for x in clipped])
    np.testing.assert_allclose(got, expect, rtol=1e-12)
    assert got[-1] == 0.0 or abs(got[-1]) < 1e-300


def test_softplus_gradient_at_zero_in_every_framework():
    """d/dx softplus(x) = sigmoid(x) = 1/2 at x = 0 (the tie of max(x, 0) and |x|): DPO at its reference."""
    import jax
    import jax.numpy as jnp
    import torch

    from mpo import numerics as N

    assert float(jax.grad(lambda x: N.softplus(jnp, x))(0.0)) == 0.5
    assert float(jax.grad(lambda x: -N.logsigmoid(jnp, x))(0.0)) == -0.5
    x = torch.tensor(0.0, dtype=torch.float64, requires_grad=True)
    N.softplus(torch, x).backward()
    assert float(x.grad) == 0.5
