"""Tabular policy mirror descent with exact Q in JAX: jit-able, vmap-able over MDPs (chapter 4).

The same iteration as ``tabular.policy_mirror_descent`` (whose ``pmd_step`` is called here on JAX
arrays: the projections of ``projections.py`` take their array namespace from the input):

    V^t = (I - gamma P_pi^t)^-1 r_pi^t  (jnp.linalg.solve),   Q^t = r + gamma P V^t   (L10234, L10629)
    pi^{t+1}_s = Proj^h(grad h*(eta_t Qhat^t_s + y^t_s)),     y^t = grad h(pi^t)       (eq. (2), L10300)

as one ``jax.lax.scan`` over the step sizes. Each iteration records what Theorem 2.2 (Xiao 2022,
L10323-10340) relates, as the thesis tracks them for Grid-World (L10622-10631):

    value        mu . V^t                                  (t = 0 .. T)
    q_error      max_s ||Qhat^t_s - Q^t_s||_inf            (t = 0 .. T-1)
    policy_step  max_s ||pi^{t+1}_s - pi^t_s||_1           (t = 0 .. T-1)

so that (3) reads value[t+1] - value[t] >= -q_error[t] policy_step[t] / (1 - gamma)
(``quasi_monotone_bound``). With exact Q, q_error is 0 and the values never decrease (Proposition
4.2, L6045). Noise model, so that q_error means something: ``noise`` = delta > 0 gives
Qhat^t = Q^t + delta U^t, U^t(s, a) iid uniform on [-1, 1], drawn afresh each iteration, so
q_error[t] <= delta (a bounded, zero-mean estimation error; the thesis's GAE error is neither).

Precision. ``run_pmd`` and ``run_pmd_batch`` convert to float64 and run inside
``jax.enable_x64(True)``, locally: the global JAX config is never changed. ``pmd_scan`` itself runs
in the dtype it is given; called outside an x64 context it gets float32, where the solve of
I - gamma P_pi with gamma = 0.99 (condition number up to ~(1 + gamma)/(1 - gamma) = 199 in the
sup norm) leaves errors of order 1e-5 relative in V, and values of different maps closer than that
cannot be told apart. ``jax.experimental.enable_x64`` is gone in JAX 0.9; ``jax.enable_x64`` is its
replacement.

Cost per iteration: one dense S x S LU solve, (2/3) S^3 flops (1936 states: 4.8 GFLOP).
"""

from __future__ import annotations

from functools import partial
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ConfigError, InputError
from .projections import as_potential
from .tabular import TabularMDP, exact_values, pmd_step, uniform_policy


class PMDRun(NamedTuple):
    """One run (or, from ``run_pmd_batch``, one per MDP along a leading axis): ``value`` (T+1,)
    mu . V^t, ``q_error`` (T,), ``policy_step`` (T,), ``policy`` (S, A) pi^T, ``policies``
    (T+1, S, A) pi^0..pi^T when asked for, else None."""

    value: jnp.ndarray
    q_error: jnp.ndarray
    policy_step: jnp.ndarray
    policy: jnp.ndarray
    policies: jnp.ndarray | None


def evaluate(P, r, gamma, pi):
    """Exact (V, Q) of pi in traced code (``tabular.exact_values``)."""
    return exact_values(jnp, P, r, gamma, pi)


def q_estimate(Q, key, noise):
    """Qhat = Q + noise * U, U iid uniform on [-1, 1] (the documented noise model)."""
    return Q + noise * jax.random.uniform(key, Q.shape, dtype=Q.dtype, minval=-1.0, maxval=1.0)


def pmd_iterations(P, r, mu, gamma, etas, pi0, y0, key, noise, update: Callable, keep_policies: bool = False) -> PMDRun:
    """The PMD loop every tabular run shares, one ``jax.lax.scan`` over the step sizes: evaluate pi
    exactly, draw Qhat (``q_estimate``), then ``update(y, Qhat, eta) -> (pi, y)`` (the mirror step and
    its Bregman projection: a named potential's in ``pmd_scan``, a learned map's in
    ``learned_maps.pmd_learned``). Traced code; the callers jit it."""

    def step(carry, eta):
        pi, y, key = carry
        key, sub = jax.random.split(key)
        V, Q = evaluate(P, r, gamma, pi)
        Q_hat = q_estimate(Q, sub, noise)
        pi_new, y_new = update(y, Q_hat, eta)
        out = (mu @ V, jnp.max(jnp.abs(Q_hat - Q)), jnp.max(jnp.sum(jnp.abs(pi_new - pi), axis=-1)))
        return (pi_new, y_new, key), out + ((pi,) if keep_policies else ())

    (pi, _, _), outs = jax.lax.scan(step, (pi0, y0, key), etas)
    V_final, _ = evaluate(P, r, gamma, pi)
    value = jnp.concatenate([outs[0], (mu @ V_final)[None]])
    policies = jnp.concatenate([outs[3], pi[None]]) if keep_policies else None
    return PMDRun(value, outs[1], outs[2], pi, policies)


@partial(jax.jit, static_argnames=("potential", "method", "n_iter", "keep_policies"))
def pmd_scan(P, r, mu, gamma, etas, pi0, key, noise=0.0, *, potential, method: str = "auto",
             n_iter: int | None = None, keep_policies: bool = False) -> PMDRun:
    """Tabular PMD for len(etas) iterations from pi0 (see the module doc), in the dtype of P.

    P (S, A, S), r (S, A), mu (S,), gamma scalar, etas (T,), pi0 (S, A), key a PRNG key, noise the
    half-width of the uniform Q error (0: exact Q). ``potential`` is static, so hashable: an
    ``OmegaPotential`` or a name (not a dict). Compose with ``jax.vmap`` to batch over MDPs, keys
    or step sizes."""
    pot = as_potential(potential)

    def update(y, Q_hat, eta):
        pi_new, y_new, _ = pmd_step(y, Q_hat, eta, pot, method=method, n_iter=n_iter)
        return pi_new, y_new

    return pmd_iterations(P, r, mu, gamma, etas, pi0, pot.phi_inv(pi0), key, noise, update, keep_policies)


def quasi_monotone_bound(run: PMDRun, gamma):
    """Theorem 2.2 (3)'s lower bound on value[t+1] - value[t]: -q_error[t] policy_step[t] / (1 - gamma)."""
    return -np.asarray(run.q_error) * np.asarray(run.policy_step) / (1.0 - np.asarray(gamma)[..., None])


# --------------------------------------------------------------------------------------------------
# NumPy-facing wrappers (float64)
# --------------------------------------------------------------------------------------------------

def _etas(etas) -> np.ndarray:
    etas = np.asarray(etas, dtype=np.float64)
    if etas.ndim != 1 or etas.size == 0 or np.any(~(etas > 0)):
        raise ConfigError("step sizes must be a non-empty 1-D sequence of positive numbers (see tabular.step_sizes)")
    return etas


def _pi0(mdp: TabularMDP, pi0) -> np.ndarray:
    pi0 = uniform_policy(mdp) if pi0 is None else np.asarray(pi0, dtype=np.float64)
    if pi0.shape != (mdp.n_states, mdp.n_actions) or not np.allclose(pi0.sum(-1), 1.0):
        raise InputError(f"pi0 must be a policy of shape {(mdp.n_states, mdp.n_actions)} with rows summing to 1")
    return pi0


def stack_mdps(mdps: Sequence[TabularMDP]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(P, r, mu, gamma) stacked along a new leading axis; every MDP needs the same (S, A)."""
    shapes = {m.P.shape for m in mdps}
    if len(shapes) != 1:
        raise InputError(f"MDPs to stack need one shape (S, A, S), got {sorted(shapes)}")
    return (np.stack([m.P for m in mdps]), np.stack([m.r for m in mdps]), np.stack([m.mu for m in mdps]),
            np.array([m.gamma for m in mdps], dtype=np.float64))


def _to_numpy(run: PMDRun) -> PMDRun:
    return PMDRun(*(None if x is None else np.asarray(x) for x in run))


def run_pmd(mdp: TabularMDP, potential, etas, *, pi0=None, noise: float = 0.0, seed: int = 0,
            method: str = "auto", n_iter: int | None = None, keep_policies: bool = False) -> PMDRun:
    """``pmd_scan`` on one ``TabularMDP`` in float64; returns NumPy arrays."""
    pot = as_potential(potential)
    etas, pi0 = _etas(etas), _pi0(mdp, pi0)
    if not noise >= 0:
        raise ConfigError(f"noise must be >= 0, got {noise!r}")
    with jax.enable_x64(True):
        f64 = lambda a: jnp.asarray(a, dtype=jnp.float64)  # noqa: E731
        run = pmd_scan(f64(mdp.P), f64(mdp.r), f64(mdp.mu), f64(mdp.gamma), f64(etas), f64(pi0),
                       jax.random.key(seed), f64(noise), potential=pot, method=method, n_iter=n_iter,
                       keep_policies=keep_policies)
        return _to_numpy(jax.block_until_ready(run))


def run_pmd_batch(mdps: Sequence[TabularMDP], potential, etas, *, pi0=None, noise: float = 0.0, seed: int = 0,
                  method: str = "auto", n_iter: int | None = None, keep_policies: bool = False) -> PMDRun:
    """``pmd_scan`` vmapped over MDPs of one size (stacked P, r, mu, gamma), float64, each MDP with
    its own noise key (``jax.random.split(key(seed), len(mdps))``); every field gets a leading axis."""
    pot = as_potential(potential)
    etas = _etas(etas)
    if len(mdps) == 0:
        raise InputError("run_pmd_batch needs at least one MDP")
    P, r, mu, gamma = stack_mdps(mdps)
    pi0 = _pi0(mdps[0], pi0)
    with jax.enable_x64(True):
        f64 = lambda a: jnp.asarray(a, dtype=jnp.float64)  # noqa: E731
        keys = jax.random.split(jax.random.key(seed), len(mdps))
        one = partial(pmd_scan, potential=pot, method=method, n_iter=n_iter, keep_policies=keep_policies)
        batched = jax.vmap(one, in_axes=(0, 0, 0, 0, None, None, 0, None))
        run = batched(f64(P), f64(r), f64(mu), f64(gamma), f64(etas), f64(pi0), keys, f64(noise))
        return _to_numpy(jax.block_until_ready(run))
