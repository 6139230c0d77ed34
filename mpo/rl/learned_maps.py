"""Learned mirror maps for tabular policy mirror descent, searched by OpenAI-ES (chapter 4, small scale).

Chapter 4 learns the mirror map of PMD (eq. (2), L10300-10305) by a multi-task OpenAI-ES (eq. (9),
L10485-10503) that maximises the value PMD reaches on Grid-World configurations drawn from a training
distribution (objective (8), L10457-10462). This module is the tabular, exact-Q version of that
experiment: Q^t = r + gamma P (I - gamma P_pi)^-1 r_pi (L10622-10625) instead of GAE estimates, and
the policy is the PMD iterate itself instead of a one-layer network trained by SGD.

The learned omega-potential (deviation from the thesis, on purpose). The thesis parameterises
phi^-1 with a one-layer net of 126 units (L10478-10482). Here phi itself is learned, with

    phi_theta(z) = a e^min(z, EXP_CAP) + b z + d + sum_k c_k s_k(w_k (z - m_k)),
    a = e^theta_a > 0,  b = max(theta_b, 0),  d = -max(theta_d, 0) <= 0,
    w_k = softplus(theta_w,k) > 0,  c_k = max(theta_c,k, 0),  m_k free,
    s_k cycling over (sigmoid, softplus, relu): increasing, with limit 0 at -inf.

Why phi and not phi^-1: tabular PMD never evaluates phi^-1 at a policy. The mirror coordinates are
carried from the previous projection, y^{t+1} = max(x^t + lambda^t, phi^-1(0)) (App. C.2, see
``tabular.py``), so a step needs phi (the policy sigma(phi(x + lambda))), the normaliser lambda
(bisection on sum_a sigma(phi(x_a + lambda)) = 1, Algorithm 3, L7740-7780) and three scalars
phi^-1(0), phi^-1(1/|A|), phi^-1(1) per map, found once per theta by bisection on z. A learned phi^-1
would need a numerical inversion inside every bisection step instead.

Why it is a valid omega-potential (Definition 3.5, L5811): every term is non-decreasing and a e^z is
strictly increasing, so phi is strictly increasing and unbounded above; every hidden unit and e^z
tend to 0 at -inf, so omega = lim_{-inf} phi is d <= 0 (b = 0) or -inf (b > 0). Non-negativity uses
max(raw, 0) as ``mpo.learned`` does (an exact zero at init, and antithetic perturbations of a zero
weight still differ); a and w use exp/softplus instead so that they can never vanish (a > 0 keeps
the projection solvable; w > 0 keeps omega <= 0).

Initialisation (``theta0``): ``"negentropy"`` gives phi = e^z exactly (all other coefficients 0),
the negative entropy of chapter 4 (L10288), so PMD is NPG; ``"l2"`` gives phi = z + e^-30 e^z, l2's
identity up to 1e-13 (a cannot be 0).

The floor phi^-1(0). It is found by bisection on z in [-Z_MAX, Z_MAX]; where phi > 0 on the whole
range (b = 0 and d = 0: no exact zeros, phi^-1(0) = -inf) it is -Z_MAX = -1e4. That is exact here,
not an approximation, as long as no mirror coordinate would go below -Z_MAX: from the uniform start
|y_a - y_a'| <= sum_t eta_t max_s (max Q - min Q) <= 2 eta T / (1 - gamma) for rewards in [-1, 1]
(1280 at eta = 0.1, T = 64, gamma = 0.99), far above -1e4.

Precision. Like ``pmd_jax.run_pmd``, everything runs in float64 inside ``jax.enable_x64(True)``
(``fitness_fn`` and ``run_learned`` enter it locally); ``pmd_learned`` itself runs in the dtype it
is given.
"""

from __future__ import annotations

from functools import partial
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ConfigError
from .pmd_jax import pmd_iterations, stack_mdps
from .tabular import TabularMDP

HIDDEN = 12  # hidden units (the thesis: 126 units for phi^-1, L10478-10482)
UNITS = ("sigmoid", "softplus", "relu")  # cycled over the hidden units
EXP_CAP = 300.0  # e^z is evaluated at min(z, EXP_CAP): finite in float64 whatever the bracket
Z_MAX = 1e4  # the bisection range of the scalar levels phi^-1(0), phi^-1(1/|A|), phi^-1(1)
LEVEL_ITERS = 80  # halvings of [-Z_MAX, Z_MAX]: 2e4 / 2^80 ~ 2e-20, below float64 spacing at 1
LAMBDA_ITERS = 50  # halvings of [phi^-1(1/|A|), phi^-1(1)] - max x: width log |A| = 1.6 for e^z, 1 - 1/|A|
# for z, so 50 halvings leave lambda within ~1.4e-15 (float64 spacing near 1: 2.2e-16)
INITS = ("negentropy", "l2")
OBJECTIVES = ("final", "mean")


# --------------------------------------------------------------------------------------------------
# The monotone network phi_theta
# --------------------------------------------------------------------------------------------------

def n_params(hidden: int = HIDDEN) -> int:
    """Length of theta: (theta_a, theta_b, theta_d) then theta_w, m, theta_c with ``hidden`` each."""
    return 3 + 3 * hidden


def _unpack(theta):
    """Constrained coefficients (a, b, d, w, m, c) from the flat raw vector (see the module doc)."""
    h = (theta.shape[-1] - 3) // 3
    a = jnp.exp(theta[0])
    b = jnp.maximum(theta[1], 0.0)
    d = -jnp.maximum(theta[2], 0.0)
    w = jax.nn.softplus(theta[3:3 + h])
    m = theta[3 + h:3 + 2 * h]
    c = jnp.maximum(theta[3 + 2 * h:3 + 3 * h], 0.0)
    return a, b, d, w, m, c


_ACTS = (jax.nn.sigmoid, jax.nn.softplus, lambda u: jnp.maximum(u, 0.0))  # UNITS, in order


def phi(theta, z):
    """phi_theta(z), elementwise over any shape of z (theta a flat vector of ``n_params`` raws).
    Unit k has activation UNITS[k % 3]; each kind is evaluated on its own units only (static
    slices), since the lambda bisection evaluates phi |S| |A| LAMBDA_ITERS times per PMD step."""
    a, b, d, w, m, c = _unpack(theta)
    out = a * jnp.exp(jnp.minimum(z, EXP_CAP)) + b * z + d
    for k, act in enumerate(_ACTS):
        out = out + act(w[k::3] * (z[..., None] - m[k::3])) @ c[k::3]
    return out


def theta0(kind: str = "negentropy", hidden: int = HIDDEN) -> np.ndarray:
    """Initial raws: ``negentropy`` (phi = e^z exactly) or ``l2`` (phi = z + e^-30 e^z). Hidden units
    start with c = 0, w = 1 and centres m spread over [-6, 2] (where log pi lives for e^z)."""
    if kind not in INITS:
        raise ConfigError(f"theta0: expected one of {', '.join(INITS)}, got {kind!r}")
    th = np.zeros(n_params(hidden))
    if kind == "l2":
        th[0], th[1] = -30.0, 1.0
    th[3:3 + hidden] = np.log(np.expm1(1.0))  # softplus^-1(1)
    th[3 + hidden:3 + 2 * hidden] = np.linspace(-6.0, 2.0, hidden)
    return th


def phi_inverse(theta, level, n_iter: int = LEVEL_ITERS):
    """phi^-1(level) by bisection on [-Z_MAX, Z_MAX], clipped there (-Z_MAX where phi > level on the
    whole range: e.g. phi^-1(0) = -inf under e^z)."""
    level = jnp.asarray(level, theta.dtype)
    return _bisect(lambda z: phi(theta, z) > level, n_iter, level.shape, theta.dtype)


def _positive(theta, z):
    """Whether phi(z) > 0 mathematically: phi(z) > 0 in floats, or phi(z) - a e^z >= 0 (a e^z > 0
    even where it underflows; XLA on CPU flushes subnormals, so e^z is 0 below z ~ -708)."""
    a = jnp.exp(theta[0])
    return (phi(theta, z) > 0.0) | (phi(theta, z) - a * jnp.exp(jnp.minimum(z, EXP_CAP)) >= 0.0)


def _bisect(test, n_iter: int, shape=(), dtype=jnp.float64):
    """The crossing of an increasing boolean ``test`` on [-Z_MAX, Z_MAX] (clipped to its ends)."""
    def body(_, c):
        lo, hi = c
        mid = lo + 0.5 * (hi - lo)
        above = test(mid)
        return jnp.where(above, lo, mid), jnp.where(above, mid, hi)

    lo = jnp.full(shape, -Z_MAX, dtype)
    lo, hi = jax.lax.fori_loop(0, n_iter, body, (lo, -lo))
    return 0.5 * (lo + hi)


def levels(theta, n_actions: int, n_iter: int = LEVEL_ITERS):
    """(phi^-1(0), phi^-1(1/|A|), phi^-1(1)): the floor of the mirror coordinates (-Z_MAX where
    phi > 0 on the whole range) and the ends of the lambda bracket."""
    floor = _bisect(lambda z: _positive(theta, z), n_iter, (), theta.dtype)
    return jnp.concatenate([floor[None], phi_inverse(theta, jnp.asarray([1.0 / n_actions, 1.0], theta.dtype), n_iter)])


# --------------------------------------------------------------------------------------------------
# Projection and PMD
# --------------------------------------------------------------------------------------------------

def project(theta, x, lv=None, n_iter: int = LAMBDA_ITERS):
    """pi = sigma(phi(x + lambda)) per row of x (last axis = actions); returns (pi, lambda).

    Bracket: at lambda = phi^-1(1/|A|) - max x every action has phi <= 1/|A| (sum <= 1); at
    phi^-1(1) - max x the top action alone has phi = 1 (sum >= 1). As ``projections.project_bisection``,
    it returns the end whose sum is closer to 1, unrenormalised."""
    lv = levels(theta, x.shape[-1]) if lv is None else lv
    top = jnp.max(x, axis=-1)

    def total(lam):
        return jnp.sum(jnp.maximum(phi(theta, x + lam[..., None]), 0.0), axis=-1)

    def body(_, c):
        lo, hi = c
        mid = lo + 0.5 * (hi - lo)
        above = total(mid) > 1.0
        return jnp.where(above, lo, mid), jnp.where(above, mid, hi)

    lo, hi = jax.lax.fori_loop(0, n_iter, body, (lv[1] - top, lv[2] - top))
    lam = jnp.where(jnp.abs(total(hi) - 1.0) < jnp.abs(total(lo) - 1.0), hi, lo)
    return jnp.maximum(phi(theta, x + lam[..., None]), 0.0), lam


@partial(jax.jit, static_argnames=("n_iter",))
def pmd_learned(theta, P, r, mu, gamma, etas, key=None, noise=0.0, n_iter: int = LAMBDA_ITERS):
    """Tabular PMD under phi_theta from the uniform policy; returns mu . V^t for t = 0 .. T.

    The step is ``tabular.pmd_step``'s: x = eta (Qhat - max_a Qhat) + y, pi = sigma(phi(x + lambda)),
    y <- max(x + lambda, phi^-1(0)), with y^0 = phi^-1(1/|A|) (grad h of the uniform policy).
    Qhat is the exact Q plus ``noise`` times iid U[-1, 1], drawn from ``key`` exactly as
    ``pmd_jax.pmd_scan`` draws it (the same key gives a baseline the same errors); noise 0 is exact Q.
    theta is traced, so ``jax.vmap`` over a population (and over MDPs) works."""
    S, A = r.shape
    lv = levels(theta, A)
    pi0 = jnp.full((S, A), 1.0 / A, dtype=r.dtype)
    y0 = jnp.full((S, A), lv[1], dtype=r.dtype)

    key = jax.random.key(0) if key is None else key

    def update(y, Q_hat, eta):
        x = eta * (Q_hat - jnp.max(Q_hat, axis=-1, keepdims=True)) + y
        pi_new, lam = project(theta, x, lv, n_iter)
        return pi_new, jnp.maximum(x + lam[..., None], lv[0])

    return pmd_iterations(P, r, mu, gamma, etas, pi0, y0, key, noise, update).value


def _f64(a):
    return jnp.asarray(a, dtype=jnp.float64)


def run_learned(theta, mdps: Sequence[TabularMDP], etas, *, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """``pmd_learned`` in float64 on each MDP (one size); returns the value curves (n_mdps, T+1). The
    Q errors (``noise`` > 0) use ``pmd_jax.run_pmd_batch``'s keys: the same seed, the same errors."""
    P, r, mu, gamma = stack_mdps(mdps)
    with jax.enable_x64(True):
        keys = jax.random.split(jax.random.key(seed), len(mdps))
        run = jax.vmap(pmd_learned, in_axes=(None, 0, 0, 0, 0, None, 0, None))
        return np.asarray(run(_f64(theta), _f64(P), _f64(r), _f64(mu), _f64(gamma), _f64(etas), keys, _f64(noise)))


def fitness_fn(mdps: Sequence[TabularMDP], etas, *, objective: str = "final", noise: float = 0.0):
    """An ``mpo.es.search`` fitness: member i runs PMD on the training MDP drawn by its key
    (``jax.random.randint(keys[i], (), 0, len(mdps))``) with the Q errors of the same key (``noise``),
    so antithetic partners, which share a key, share the MDP and the errors; the fitness is mu . V^T (``final``) or the mean of mu . V^t over t = 0 .. T
    (``mean``, the area under the value curve).

    Not normalised per MDP: under ``shaping="pair_rank"`` a pair only contributes the sign of its
    difference on one shared MDP, so any per-MDP affine normalisation leaves the search unchanged.
    Objective (8) (L10457-10462) is not quoted in this project's notes; ``final`` follows Figure 2
    and Table 1, which report final values."""
    if objective not in OBJECTIVES:
        raise ConfigError(f"objective: expected one of {', '.join(OBJECTIVES)}, got {objective!r}")
    P, r, mu, gamma = stack_mdps(mdps)
    etas = np.asarray(etas, dtype=np.float64)
    reduce = (lambda v: v[-1]) if objective == "final" else (lambda v: jnp.mean(v))  # noqa: E731

    def one(theta, key, P, r, mu, gamma, etas, noise):
        k_mdp, k_noise = jax.random.split(key)
        idx = jax.random.randint(k_mdp, (), 0, len(mdps))
        return reduce(pmd_learned(theta, P[idx], r[idx], mu[idx], gamma[idx], etas, k_noise, noise))

    batched = jax.jit(jax.vmap(one, in_axes=(0, 0, None, None, None, None, None, None)))

    def fitness(population, keys, generation=0):  # generation: unused (the keys carry the randomness)
        with jax.enable_x64(True):
            out = batched(_f64(population), keys, _f64(P), _f64(r), _f64(mu), _f64(gamma), _f64(etas), _f64(noise))
            return np.asarray(out)

    return fitness


# --------------------------------------------------------------------------------------------------
# Map files
# --------------------------------------------------------------------------------------------------

FORMAT = "mpo.rl.learned_phi/1"


def save_theta(path, theta, **provenance):
    """A learned phi_theta as JSON (``{"format", "theta", "hidden", ...provenance}``), written atomically."""
    from .map_files import write

    theta = np.asarray(theta, dtype=np.float64)
    if theta.ndim != 1 or (theta.size - 3) % 3:
        raise ConfigError(f"theta: expected 3 + 3 x hidden numbers, got shape {theta.shape}")
    return write(path, FORMAT, "theta", theta, hidden=(theta.size - 3) // 3, **provenance)


def load_theta(path) -> np.ndarray:
    """theta from a map file written by ``save_theta``, or a ConfigError naming the file."""
    from .map_files import read

    return read(path, FORMAT, "theta", lambda v: None if v.size >= 3 and (v.size - 3) % 3 == 0 else
                f"expected 3 + 3 x hidden finite numbers, got {v.size}",
                "`mpo rl` with method pmd_search: <run folder>/search/map.json")
