"""One definition, three frameworks: NumPy, JAX (jit, grad, vmap) and PyTorch (autograd) agree."""

from pathlib import Path

import numpy as np
import pytest

import mpo
from conftest import SAMPLE_HP, random_batch, to_jax, to_torch

torch = pytest.importorskip("torch")

OBJECTIVES = {name: mpo.objective(name, **SAMPLE_HP[name]) for name in mpo.list_objectives()}
OBJECTIVES["learned_dpo"] = mpo.learned_objective("dpo", beta=0.3, logp_norm=(-20.0, 10.0))
OBJECTIVES["learned_orpo"] = mpo.learned_objective("orpo", lam=0.5)
OBJECTIVES["learned_orpo_squashed"] = mpo.learned_objective("orpo", lam=0.5, logp_norm=(-8.0, 4.0), margin_norm=(0.0, 5.0),
                                                            hidden_input="squashed")


def _perturbed(obj, seed=0):
    """A learned objective moved away from its start, so the hidden layer contributes."""
    if not mpo.learned_parts(obj):
        return obj
    theta = mpo.flat_params(obj)
    return mpo.with_flat_params(obj, theta + 0.05 * np.random.default_rng(seed).normal(size=theta.shape))


@pytest.mark.parametrize("name", list(OBJECTIVES))
def test_numpy_jax_torch_values_and_gradients_agree(name, jax_x64):
    jax = jax_x64
    obj = _perturbed(OBJECTIVES[name])
    batch = random_batch(seed=11, size=12)

    ref = obj(batch)
    assert isinstance(ref, np.ndarray) and ref.shape == (12,) and ref.dtype == np.float64

    tb = to_torch(batch)
    t_loss = obj(tb)
    assert isinstance(t_loss, torch.Tensor) and t_loss.dtype == torch.float64
    grads = torch.autograd.grad(t_loss.sum(), [tb.logp_chosen, tb.logp_rejected], allow_unused=True)
    t_grad = np.stack([np.zeros(12) if g is None else g.numpy() for g in grads])  # sft ignores ll

    jb = to_jax(batch)
    j_loss = jax.jit(obj)(jb)
    grad_fn = jax.jit(jax.grad(lambda lw, ll: obj(jb._replace(logp_chosen=lw, logp_rejected=ll)).sum(), argnums=(0, 1)))
    j_grad = np.stack([np.asarray(g) for g in grad_fn(jb.logp_chosen, jb.logp_rejected)])

    np.testing.assert_allclose(t_loss.detach().numpy(), ref, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(np.asarray(j_loss), ref, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(j_grad, t_grad, rtol=1e-10, atol=1e-10)
    assert np.all(np.isfinite(t_grad))


@pytest.mark.parametrize("name", [n for n in OBJECTIVES if n != "kto"])  # KTO couples pairs through z0
def test_jax_vmap_over_pairs_matches_batch(name, jax_x64):
    jax = jax_x64
    obj = _perturbed(OBJECTIVES[name])
    jb = to_jax(random_batch(seed=12, size=8, progress=np.full(8, 0.37)))  # every field mapped
    single = jax.vmap(lambda b: obj(jax.tree.map(lambda x: x[None], b))[0])(jb)
    np.testing.assert_allclose(np.asarray(single), np.asarray(obj(jb)), rtol=1e-12, atol=1e-12)


def test_jax_vmap_over_a_population_of_learned_objectives(jax_x64):
    """An ES population: one compiled program evaluates many perturbed objectives at once."""
    jax = jax_x64
    import jax.numpy as jnp

    base = mpo.learned_objective("orpo", lam=0.5)
    theta = mpo.flat_params(base)
    pop = theta + 0.05 * np.random.default_rng(1).normal(size=(6, theta.size))
    batch = random_batch(seed=13, size=10)
    jb = to_jax(batch)

    @jax.jit
    def losses(thetas):
        return jax.vmap(lambda th: mpo.with_flat_params(base, th)(jb).mean())(thetas)

    got = np.asarray(losses(jnp.asarray(pop)))
    want = np.array([mpo.with_flat_params(base, p)(batch).mean() for p in pop])
    np.testing.assert_allclose(got, want, rtol=1e-10)
    assert np.ptp(got) > 0  # the perturbations matter


def test_learned_objective_file_loads_identically_in_jax_and_torch(tmp_path, jax_x64):
    obj = _perturbed(mpo.learned_objective("dpo", beta=0.2, logp_norm=(-15.0, 5.0)), seed=3)
    path = mpo.save_objective(obj, tmp_path / "found.json", metadata={"task": "tla"})
    loaded = mpo.load_objective(path)
    batch = random_batch(seed=14)
    a = obj(batch)
    b = loaded(to_torch(batch)).detach().numpy()
    c = np.asarray(loaded(to_jax(batch)))
    np.testing.assert_allclose(b, a, rtol=1e-12)
    np.testing.assert_allclose(c, a, rtol=1e-12)
    assert loaded.params["phi_inv"].shift == -15.0 and loaded.params["phi_inv"].scale == 5.0


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "recipes" / "discover" / "found").glob("*.json")),
                         ids=lambda p: p.stem)
def test_shipped_found_objectives_train_at_llm_scale_in_float32(path):
    """What a search found on trajectories (norms of thousands of nats) goes to the LLM rows unchanged: on
    sequence log-likelihoods of tens to hundreds of nats, in float32 as a trainer runs it, the loss and
    its gradients are finite and the chosen answer is pushed up."""
    obj = mpo.load_objective(path)
    rng = np.random.default_rng(0)
    lw = torch.tensor(rng.uniform(-300.0, -5.0, 64), dtype=torch.float32, requires_grad=True)
    ll = torch.tensor(rng.uniform(-300.0, -5.0, 64), dtype=torch.float32, requires_grad=True)
    n = torch.tensor(rng.integers(5, 200, 64), dtype=torch.float32)
    batch = mpo.PairBatch(lw, ll, ref_logp_chosen=lw.detach() + 1.0, ref_logp_rejected=ll.detach() - 1.0,
                           len_chosen=n, len_rejected=n)
    loss = obj(batch).mean()
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(lw.grad).all() and torch.isfinite(ll.grad).all()
    assert (lw.grad <= 0).all() and lw.grad.abs().sum() > 0  # descent raises log pi(chosen)
