"""Bregman projections onto the probability simplex for omega-potential mirror maps (AMPO chapter).

An omega-potential phi (Definition 3.5, thesis L5811) induces the mirror map
h_phi(p) = sum_a int_1^p_a phi^-1(t) dt, and the Bregman projection of the dual point x (x = eta f_s in
Algorithm 1, Line 2, L5640-5657) onto the simplex is, by Krichene et al.'s Proposition 2 (Prop. C.1,
eq. (32)),

    pi_a = sigma(phi(x_a + lambda)),   sigma(z) = max(z, 0),   lambda such that sum_a pi_a = 1,   (13)

i.e. pi = argmin_{p in simplex} h_phi(p) - <x, p>, which is D_h(p, grad h*(x)) up to a constant in p.
Every function here works on the last axis (actions) and maps over any leading axes (states), takes
its array namespace from its input (NumPy or JAX; ``jax.jit`` and ``jax.vmap`` trace through) and
returns ``Projection(pi, log_pi, lam)``: AMPO's regression target (14) needs lambda.

What is shared with ``mpo/mirror_maps.py`` and why the RL side needs more. The objective library
defines each map once as u = phi^-1, evaluated at a probability given in log space
(``MAPS[name].u(xp, log p, log(1 - p), **params)``), because MPO's objectives only ever apply
phi^-1 to trajectory probabilities. This module reuses those definitions (names, parameters,
validation through ``MirrorMap`` and the formula of phi^-1 itself) and adds what a projection needs
and the objectives never do: phi itself (the policy is phi of a dual vector), log sigma(phi) in
closed form where it exists, phi^-1(0), omega, the mirror map h_phi (for D_h in the theory's bounds)
and the projection algorithms. phi is written here as the exact inverse of the library's u, constants
included: the library drops additive constants of phi^-1 where the thesis does (negative entropy is
u = log p, so phi(x) = e^x as in chapter 4, L10288, rather than e^(x-1) as in chapter 3, Example 3.7);
such a constant only shifts lambda, never pi. The library clips probabilities at 1 - 1e-6 for
trajectory densities; here phi^-1 is evaluated without that clip, since a policy's probabilities are
exactly 0 or 1 at deterministic actions.

Exact zeros. l2, Tsallis with q > 1, sinh and eps-negentropy (eps > 0) put exact zero probability on
actions with x_a + lambda below phi^-1(0). The negative entropy, logit, tanh and Tsallis with q < 1
never do (phi > 0); tanh is evaluated as sigmoid(2z) = tanh(z)/2 + 1/2, which reaches zero only by
float underflow (z below about -44 in float32), whereas tanh(z)/2 + 1/2 is exactly 0 in float32 from
about z = -9. ``log_pi`` is -inf only where pi = 0: for the maps with exact zeros, exactly at them;
for the others it stays finite even where pi underflows (closed forms in log space: log_softmax,
log sigmoid(2z), ...). -inf logits are safe for ``jax.random.categorical`` (Gumbel-max: -inf plus
Gumbel noise never wins while one action is finite); never put them through KL or entropy terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, NamedTuple

import array_api_compat
import array_api_compat.numpy  # noqa: F401  (the submodule phi_inv_at uses; not imported by the package itself)
import numpy as np

from ..errors import ConfigError, InputError, nearest
from ..mirror_maps import MAPS, MirrorMap
from ..numerics import namespace, safe_log

# Names accepted besides ``mpo.mirror_maps.MAPS``'s: the RL chapters call ``log`` the negative entropy.
ALIASES = {"negentropy": "log"}

METHODS = ("auto", "exact", "bisection")


class Projection(NamedTuple):
    """pi = sigma(phi(x + lam)) on the last axis; ``log_pi`` its log (-inf only where pi = 0, see the
    module doc); ``lam`` has the input's shape without its last axis."""

    pi: Any
    log_pi: Any
    lam: Any


# --------------------------------------------------------------------------------------------------
# phi for each map of mpo.mirror_maps.MAPS (phi^-1 lives there)
# --------------------------------------------------------------------------------------------------

def _logsigmoid(xp, z):
    """log sigmoid(z) = -log(1 + e^-z), exact for every z including -inf (numerics.logsigmoid builds
    its zero as 0 * z, which is NaN at z = -inf, an input projections accept: a forbidden action)."""
    return -xp.logaddexp(xp.zeros_like(z), -z)


def _sigmoid(xp, z):
    return xp.exp(_logsigmoid(xp, z))


def _xlogx(xp, p):
    """p log p, 0 at p = 0."""
    pos = p > 0
    return xp.where(pos, p * xp.log(xp.where(pos, p, 1.0)), 0.0 * p)


def _tsallis_base(xp, z, q):
    """(q - 1) z / q, the base of phi_q(z) = [sigma((q - 1) z / q)]^(1/(q - 1)) (eq. (40), L7805)."""
    return (q - 1.0) * z / q


def _phi_tsallis(xp, z, q):
    if q == 1.0:
        return xp.exp(z)
    base = _tsallis_base(xp, z, q)
    pos = base > 0
    val = xp.where(pos, base, 1.0) ** (1.0 / (q - 1.0))
    # q > 1: sigma clips the base at 0, phi = 0 below z = 0. q < 1: the domain is z < 0 and phi -> +inf
    # at its edge u = 0; the projection's bracket keeps z <= phi^-1(1) < 0 there.
    return xp.where(pos, val, 0.0 if q > 1.0 else math.inf)


def _log_tsallis(xp, z, q):
    if q == 1.0:
        return z
    base = _tsallis_base(xp, z, q)
    pos = base > 0
    val = xp.log(xp.where(pos, base, 1.0)) / (q - 1.0)
    return xp.where(pos, val, -math.inf if q > 1.0 else math.inf)


def _h_tsallis(xp, p, q):
    if q == 1.0:
        return _xlogx(xp, p) - p
    return p**q / (q - 1.0)


def _h_logit(xp, p):
    return _xlogx(xp, p) + _xlogx(xp, 1.0 - p)


@dataclass(frozen=True)
class _PhiDef:
    phi: Callable[..., Any]  # (xp, z, **params) -> phi(z), before sigma (may be negative)
    log_policy: Callable[..., Any] | None  # (xp, z, **params) -> log sigma(phi(z)) in closed form
    h: Callable[..., Any]  # (xp, p, **params) -> int^p phi^-1, per coordinate, up to a constant
    omega: Callable[[Mapping[str, float]], float]  # lim_{z -> -inf} phi(z)
    phi_inv_zero: Callable[[Mapping[str, float]], float]  # phi^-1(0) (-inf where phi > 0)
    exact: Callable[[Mapping[str, float]], str | None]  # closed-form or finite projection, if any


_NONE = lambda p: None  # noqa: E731

PHIS: dict[str, _PhiDef] = {
    # u = log p: phi = e^z, omega = 0; softmax (Example 3.2 and 3.7, eq. (8))
    "log": _PhiDef(lambda xp, z: xp.exp(z), lambda xp, z: z, lambda xp, p: _xlogx(xp, p) - p,
                   lambda p: 0.0, lambda p: -math.inf, lambda p: "softmax"),
    # u = logit p: phi = sigmoid
    "logit": _PhiDef(lambda xp, z: _sigmoid(xp, z), lambda xp, z: _logsigmoid(xp, z), lambda xp, p: _h_logit(xp, p),
                     lambda p: 0.0, lambda p: -math.inf, _NONE),
    # u = p: phi = identity, omega = -inf; Euclidean projection (Example 3.6, eq. (16), L7716)
    "l2": _PhiDef(lambda xp, z: z, None, lambda xp, p: 0.5 * p * p,
                  lambda p: -math.inf, lambda p: 0.0, lambda p: "euclidean"),
    # u = q/(q-1) p^(q-1): eq. (40), L7805-7830. h = p^q/(q-1) = int phi^-1 + const; (40)'s
    # log_q(y) = -y^(q-1)/(q-1) has the opposite sign (a concave h for q > 1).
    "tsallis": _PhiDef(_phi_tsallis, _log_tsallis, _h_tsallis,
                       lambda p: 0.0, lambda p: 0.0 if p["q"] > 1.0 else -math.inf,
                       lambda p: "softmax" if p["q"] == 1.0 else None),
    # u = asinh(p/b): phi = b sinh, omega = -inf; eq. (41), L7862-7880
    "sinh": _PhiDef(lambda xp, z, b: b * xp.sinh(z), None,
                    lambda xp, p, b: p * xp.asinh(p / b) - xp.sqrt(p * p + b * b),
                    lambda p: -math.inf, lambda p: 0.0, _NONE),
    # u = artanh(2p - 1) = logit(p)/2: phi = tanh(z)/2 + 1/2 = sigmoid(2z); eq. (42), L7892-7910.
    # h = (1/2)(p log p + (1-p) log(1-p)) = (1/2)(2p-1) artanh(2p-1) + (1/4) log p(1-p), whose gradient
    # is artanh(2p - 1); (42) prints (1/2) log p(1-p), which is not an antiderivative of phi^-1.
    "tanh": _PhiDef(lambda xp, z: _sigmoid(xp, 2.0 * z), lambda xp, z: _logsigmoid(xp, 2.0 * z),
                    lambda xp, p: 0.5 * _h_logit(xp, p), lambda p: 0.0, lambda p: -math.inf, _NONE),
    # u = log(p + eps) + 1: phi = e^(z-1) - eps, omega = -eps; Algorithm 2 (L7587-7604)
    "eps_negentropy": _PhiDef(
        lambda xp, z, eps: xp.exp(z - 1.0) - eps,
        lambda xp, z, eps: z - 1.0 if eps == 0.0 else safe_log(xp, xp.maximum(xp.exp(z - 1.0) - eps, 0.0)),
        lambda xp, p, eps: _xlogx(xp, p + eps),
        lambda p: -p["eps"], lambda p: 1.0 + math.log(p["eps"]) if p["eps"] > 0 else -math.inf,
        lambda p: "eps_negentropy"),
}
assert set(PHIS) == set(MAPS), "every mirror map of mpo.mirror_maps needs its phi here"


@dataclass(frozen=True, eq=False)
class OmegaPotential:
    """An omega-potential phi and its mirror map h_phi, named as in ``mpo.mirror_maps.MAPS``.

    ``phi_inv`` is the library's u evaluated at a probability in [0, 1] without its 1 - 1e-6 clip;
    ``phi``, ``policy`` (sigma o phi), ``log_policy``, ``h``, ``omega`` and ``phi_inv_zero`` are
    defined in ``PHIS`` as its exact inverse and antiderivative. Hashable, so it can be a static
    argument of ``jax.jit``.

    >>> pot = potential("tsallis", q=1.5)
    >>> round(float(project(np.array([0.3, -0.2, 1.0]), pot).pi.sum()), 12)
    1.0
    """

    mirror_map: MirrorMap

    @property
    def name(self) -> str:
        return self.mirror_map.name

    @property
    def params(self) -> Mapping[str, float]:
        return self.mirror_map.params

    def __eq__(self, other):
        return isinstance(other, OmegaPotential) and self.key == other.key

    def __hash__(self):
        return hash(self.key)

    @property
    def key(self):
        return (self.name, tuple(sorted(self.params.items())))

    def describe(self) -> str:
        return self.mirror_map.describe()

    @property
    def _def(self) -> _PhiDef:
        return PHIS[self.name]

    @property
    def omega(self) -> float:
        return self._def.omega(self.params)

    @property
    def phi_inv_zero(self) -> float:
        """phi^-1(0): the floor of the mirror coordinates, max(x + lambda, phi^-1(0)) (App. C.2)."""
        return self._def.phi_inv_zero(self.params)

    @property
    def exact_zeros(self) -> bool:
        """Whether the projection can give probability exactly 0 (phi^-1(0) finite)."""
        return math.isfinite(self.phi_inv_zero)

    @property
    def exact_method(self) -> str | None:
        """'softmax', 'euclidean' or 'eps_negentropy' where the projection has a finite algorithm."""
        return self._def.exact(self.params)

    def phi(self, z):
        """phi(z), before sigma (negative below phi^-1(0) for l2 and sinh)."""
        return self._def.phi(namespace(z), z, **self.params)

    def policy(self, z):
        """sigma(phi(z)) = max(phi(z), 0), the unnormalised policy of eq. (13)."""
        xp = namespace(z)
        with np.errstate(over="ignore"):  # NumPy: b sinh(z) = -inf far below phi^-1(0), then sigma gives 0
            return xp.maximum(self._def.phi(xp, z, **self.params), 0.0)

    def log_policy(self, z):
        """log sigma(phi(z)): closed form where one exists, else log with -inf exactly at zero."""
        xp = namespace(z)
        if self._def.log_policy is not None:
            return self._def.log_policy(xp, z, **self.params)
        return safe_log(xp, self.policy(z))

    def phi_inv(self, p, log_p=None):
        """phi^-1(p) for p in [0, 1] (``grad h``), through ``mpo.mirror_maps.MAPS[name].u``.

        ``log_p`` may be passed where it is known more accurately than log(p) (a softmax's tiny
        probabilities)."""
        xp = namespace(p)
        lp = safe_log(xp, p) if log_p is None else log_p
        l1mp = safe_log(xp, 1.0 - p)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            u = MAPS[self.name].u(xp, lp, l1mp, **self.params)
        # p = 0 is phi^-1(0) by definition (the library's log-space forms give NaN or a capped value there)
        return xp.where(p > 0, u, self.phi_inv_zero)

    def h(self, p):
        """h_phi(p) = sum over the last axis of int^p_a phi^-1, up to an additive constant."""
        xp = namespace(p)
        return xp.sum(self._def.h(xp, p, **self.params), axis=-1)

    def phi_inv_at(self, probs) -> np.ndarray:
        """phi^-1 at Python probabilities, exactly, in float64 NumPy (for brackets and constants)."""
        p = np.asarray(probs, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            lp, l1mp = np.log(p), np.log1p(-p)
            out = np.asarray(MAPS[self.name].u(array_api_compat.numpy, lp, l1mp, **self.params), dtype=np.float64)
        # The library caps exponents for Tsallis q < 1 (phi^-1(p) -> -inf as p -> 0): restore the limit.
        return np.where(p == 0, self.phi_inv_zero, out)


def potential(name: str = "negentropy", **params) -> OmegaPotential:
    """The omega-potential called ``name`` (a ``mpo.mirror_maps`` name or ``negentropy``) with its
    parameters (``tsallis``: q > 0; ``sinh``: b > 0; ``eps_negentropy``: eps >= 0)."""
    key = ALIASES.get(name, name)
    if key not in MAPS:
        known = list(ALIASES) + list(MAPS)
        raise ConfigError(f"unknown omega-potential {name!r}; known: {', '.join(known)}.{nearest(name, known)}")
    return OmegaPotential(MirrorMap(key, params))


def as_potential(spec) -> OmegaPotential:
    """An ``OmegaPotential`` from itself, a name, a ``MirrorMap`` or a dict ``{"name": ..., **params}``."""
    from .piecewise_map import NAME as PIECEWISE, PiecewiseLinearPotential, from_spec

    if isinstance(spec, (OmegaPotential, PiecewiseLinearPotential)):
        return spec
    if isinstance(spec, MirrorMap):
        return OmegaPotential(spec)
    if isinstance(spec, str) and spec != PIECEWISE:
        return potential(spec)
    if isinstance(spec, str) or (isinstance(spec, Mapping) and (spec.get("name") == PIECEWISE or "file" in spec)):
        return from_spec({"name": spec} if isinstance(spec, str) else spec)  # chapter 4's learned class
    if isinstance(spec, Mapping) and "name" in spec:
        d = dict(spec)
        return potential(d.pop("name"), **d)
    raise ConfigError(
        f"cannot read an omega-potential from {spec!r}; pass a name such as 'l2', a dict such as "
        "{'name': 'tsallis', 'q': 1.5} or {'file': 'map.json'}, or mpo.rl.projections.potential(...)"
    )


def list_potentials() -> list[str]:
    return list(ALIASES) + list(MAPS) + ["piecewise_linear"]


# --------------------------------------------------------------------------------------------------
# Projections
# --------------------------------------------------------------------------------------------------

def _check_input(x):
    xp = namespace(x)
    if not xp.isdtype(x.dtype, "real floating"):
        raise InputError(f"projection input must be a real floating array, got dtype {x.dtype}; cast it first")
    if x.ndim == 0 or x.shape[-1] < 1:
        raise InputError(f"projection input needs a last axis of actions, got shape {tuple(x.shape)}")
    if isinstance(x, np.ndarray):
        # NaN, +inf, or a row with every action at -inf has no projection (unchecked, Tsallis maps with
        # q > 1 return all zeros: not a policy); -inf alone marks a forbidden action. Arrays inside traced
        # JAX code cannot be inspected here; their callers check their inputs.
        bad = np.isnan(x) | (x == np.inf)
        if bad.any():
            at = tuple(int(i) for i in np.argwhere(bad)[0])
            raise InputError(f"projection input has {x[at]} at index {at}; a projection needs finite mirror "
                             f"coordinates (-inf only for forbidden actions): check the Q-values and step sizes "
                             f"that produced them")
        dead = np.all(x == -np.inf, axis=-1)
        if dead.any():
            at = tuple(int(i) for i in np.argwhere(dead)[0])
            raise InputError(f"projection input row {at} forbids every action (all -inf): no policy is left")
    return xp


def _sorted_desc(xp, x):
    return xp.sort(x, axis=-1, descending=True)


def _count(xp, x):
    return xp.arange(1, x.shape[-1] + 1, dtype=x.dtype)


def _lse_top_k(xp, xs):
    """log sum_{i <= k} e^(xs_i) for every k, xs sorted in decreasing order."""
    top = xs[..., :1]
    return top + xp.log(xp.cumulative_sum(xp.exp(xs - top), axis=-1))


# Every candidate lambda_k below solves sum_{a in top k} phi(x_a + lambda) = 1. For any k,
# sum_a sigma(phi(x_a + lambda_k)) >= that partial sum = 1, so lambda_k >= lambda*, with equality when
# the top k is the support: lambda* = min_k lambda_k. This is the sort-based Euclidean projection of
# Wang & Carreira-Perpinan (L7716) and Krichene et al.'s Algorithm 4 (the thesis's Algorithm 2) with
# the search for the support index i* replaced by a minimum, which needs no gather.

def project_softmax(x) -> Projection:
    """Negative entropy: pi = softmax(x), lambda = -logsumexp(x) (phi = e^z; eq. (8))."""
    xp = _check_input(x)
    m = xp.max(x, axis=-1, keepdims=True)
    lam = -(m + xp.log(xp.sum(xp.exp(x - m), axis=-1, keepdims=True)))
    log_pi = x + lam
    return Projection(xp.exp(log_pi), log_pi, lam[..., 0])


def project_euclidean(x) -> Projection:
    """l2: pi = argmin_{p in simplex} ||p - x||^2 = max(x + lambda, 0) (eq. (16), L7716), with
    lambda = min_k (1 - sum_{i <= k} x_(i)) / k over x sorted in decreasing order."""
    xp = _check_input(x)
    xs = _sorted_desc(xp, x)
    lam = xp.min((1.0 - xp.cumulative_sum(xs, axis=-1)) / _count(xp, x), axis=-1, keepdims=True)
    pi = xp.maximum(x + lam, 0.0)
    return Projection(pi, safe_log(xp, pi), lam[..., 0])


def project_eps_negentropy(x, eps: float) -> Projection:
    """eps-negentropy (phi = e^(z-1) - eps): pi_a = max(e^(x_a + lambda - 1) - eps, 0), Algorithm 2
    (L7587-7604) in log space: lambda = min_k 1 + log(1 + k eps) - log sum_{i <= k} e^(x_(i))."""
    xp = _check_input(x)
    if not eps >= 0:
        raise ConfigError(f"eps_negentropy needs eps >= 0, got {eps!r}")
    xs = _sorted_desc(xp, x)
    lam_k = 1.0 + xp.log(1.0 + eps * _count(xp, x)) - _lse_top_k(xp, xs)
    lam = xp.min(lam_k, axis=-1, keepdims=True)
    pot = potential("eps_negentropy", eps=eps)
    return Projection(pot.policy(x + lam), pot.log_policy(x + lam), lam[..., 0])


# Default number of halvings. Each halving gains one bit of lambda until the bracket reaches the
# spacing of floats near lambda; after that lo and hi stop moving (mid rounds to one of them), so
# extra halvings cost time, never accuracy. Float32 has 24 significand bits, float64 53: a bracket as
# wide as |lambda| is exhausted after about 24 (53) halvings. Brackets are at most
# min(spread of x, phi^-1(1) - phi^-1(1/|A|)) wide, which can exceed |lambda| (lambda near 0, or tanh
# with one dominant action), and steep maps (Tsallis q = 3: phi = sqrt(2z/3), infinite slope at 0)
# need lambda finer than the sum's resolution. Measured max |sum pi - 1| on 2000 random rows of 7
# actions: float32 stops improving at 24 halvings (2e-7) for l2, Tsallis 1.5, sinh, tanh and the
# negative entropy, at 28 (8e-6) for Tsallis 3; float64 at 53 (5e-16) and 56 (1.4e-14). Hence
# 32 and 61 (tests/test_rl_projections.py::test_bisection_iteration_count keeps this true).
BISECTION_ITERS = {2: 16, 4: 32, 8: 61}


def _loop(xp, n: int, body, init):
    if array_api_compat.is_jax_namespace(xp):
        import jax  # only reached when the caller already uses JAX

        return jax.lax.fori_loop(0, n, lambda i, c: body(c), init)
    c = init
    for _ in range(n):
        c = body(c)
    return c


def bisection_bracket(x, pot: OmegaPotential):
    """(lo, hi) with sum_a sigma(phi(x_a + lo)) <= 1 <= sum_a sigma(phi(x_a + hi)).

    lo = phi^-1(1/|A|) - max x puts every action at or below 1/|A| (Algorithm 3's lower end, L7745).
    hi = min_k phi^-1(1/k) - x_(k) puts the top k at or above 1/k each; k = 1 is Algorithm 3's upper
    end phi^-1(1) - max x, which is +inf for tanh and logit (phi < 1), hence the minimum over k."""
    xp = namespace(x)
    n = x.shape[-1]
    u = xp.asarray(pot.phi_inv_at(1.0 / np.arange(1, n + 1)), dtype=x.dtype)
    xs = _sorted_desc(xp, x)
    lo = u[n - 1] - xs[..., 0]
    hi = xp.min(u - xs, axis=-1)
    # A single finite action under a map with phi < 1 has no finite upper end: any wide end will do.
    hi = xp.where(hi < math.inf, hi, lo + 64.0)
    return lo, hi


def project_bisection(x, pot, n_iter: int | None = None) -> Projection:
    """Any omega-potential: lambda by bisection on sum_a sigma(phi(x_a + lambda)) = 1 (Algorithm 3,
    L7740-7780), ``n_iter`` halvings (default ``BISECTION_ITERS`` by dtype).

    Unlike Algorithm 3, which returns x~(upper end) (a sum >= 1) after an L1 tolerance, this returns
    whichever end's sum is closer to 1, unrenormalised: pi = sigma(phi(x + lam)) holds exactly, and
    |sum pi - 1| is at float resolution after the default count."""
    xp = _check_input(x)
    pot = as_potential(pot)
    if n_iter is None:
        n_iter = BISECTION_ITERS.get(np.dtype(x.dtype).itemsize, 61)
    if not (isinstance(n_iter, int) and n_iter >= 0):
        raise ConfigError(f"n_iter must be an integer >= 0 (number of halvings), got {n_iter!r}")

    if x.shape[-1] == 1:  # one action: pi = 1, lambda = phi^-1(1) - x (+inf for tanh and logit)
        lam = xp.asarray(pot.phi_inv_at(1.0), dtype=x.dtype) - x[..., 0]
        return Projection(xp.ones_like(x), xp.zeros_like(x), lam)

    def total(lam):
        return xp.sum(pot.policy(x + lam[..., None]), axis=-1)

    def body(c):
        lo, hi = c
        mid = lo + 0.5 * (hi - lo)
        above = total(mid) > 1.0
        return xp.where(above, lo, mid), xp.where(above, mid, hi)

    lo, hi = _loop(xp, n_iter, body, bisection_bracket(x, pot))
    lam = xp.where(xp.abs(total(hi) - 1.0) < xp.abs(total(lo) - 1.0), hi, lo)
    z = x + lam[..., None]
    return Projection(pot.policy(z), pot.log_policy(z), lam)


def project(x, pot="negentropy", *, method: str = "auto", n_iter: int | None = None) -> Projection:
    """Bregman projection of grad h*(x) onto the simplex, per row of x (last axis = actions).

    pi = argmin_{p in simplex} D_h(p, grad h*(x)) = sigma(phi(x + lambda)) (eq. (13)).
    ``method``: ``auto`` (the finite algorithm where the map has one, else bisection), ``exact``
    (error if none), ``bisection`` (Algorithm 3 for every map, ``n_iter`` halvings).

    >>> project(np.array([[1.0, 0.2, -3.0]]), "l2").pi
    array([[0.9, 0.1, 0. ]])
    """
    pot = as_potential(pot)
    if method not in METHODS:
        raise ConfigError(
            f"unknown projection method {method!r}; use one of {', '.join(METHODS)}.{nearest(method, METHODS)}"
        )
    exact = pot.exact_method
    if method == "exact" and exact is None:
        raise ConfigError(
            f"mirror map {pot.describe()} has no exact projection (only negentropy, l2, eps_negentropy "
            "and tsallis with q = 1 do); use method='bisection' or 'auto'"
        )
    if method == "bisection" or exact is None:
        return project_bisection(x, pot, n_iter)
    if exact == "softmax":
        return project_softmax(x)
    if exact == "euclidean":
        return project_euclidean(x)
    return project_eps_negentropy(x, pot.params["eps"])


def mirror_coordinates(x, lam, pot):
    """grad h(pi) for pi = sigma(phi(x + lam)): max(x + lam, phi^-1(0)), per action.

    The identity of App. C.2 behind eq. (14) (L7330-7360): phi^-1(sigma(phi(z))) = max(z, phi^-1(0)).
    It gives grad h of a projected policy exactly, without evaluating phi^-1 at pi (no log 0 where
    pi underflows, no artanh(1) where a tanh probability rounds to 1). At an exact zero it is the
    subgradient phi^-1(0) that Algorithm 1 and eq. (14) use."""
    xp = namespace(x)
    pot = as_potential(pot)
    return xp.maximum(x + lam[..., None], pot.phi_inv_zero)


def bregman_divergence(p, q, pot, grad_q=None):
    """D_h(p, q) = h(p) - h(q) - <grad h(q), p - q> over the last axis.

    ``grad_q`` (e.g. ``mirror_coordinates``) replaces phi^-1(q) where q came from a projection."""
    xp = namespace(p, q)
    pot = as_potential(pot)
    g = pot.phi_inv(q) if grad_q is None else grad_q
    diff = p - q
    # 0 * (-inf) where both are 0 under a map with phi^-1(0) = -inf: that coordinate contributes 0.
    inner = xp.where(diff == 0, 0.0 * diff, g * xp.where(diff == 0, 1.0, diff))
    return pot.h(p) - pot.h(q) - xp.sum(inner, axis=-1)
