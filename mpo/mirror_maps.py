"""Mirror maps as the inverse omega-potentials u = phi^-1 that MPO applies to pi(tau), in log space.

An omega-potential phi (AMPO chapter, Definition 3.5 and appendix C.2) induces the mirror map
h_phi(pi) = sum_a int_1^pi(a) phi^-1(x) dx. MPO's objectives (equations 10-12 of the MPO chapter)
only ever need phi^-1 evaluated at a trajectory probability pi(tau). Trajectory probabilities
underflow (log pi(tau) is in the thousands for 1000-step trajectories), so every map here takes
l = log pi(tau) and returns u(l) = phi^-1(exp(l)) through a closed form that never exponentiates l
where that could underflow into a log or a division.

Two kinds of map:

* log-domain maps (``log``, ``eps_negentropy``) are defined for every real l, including positive
  log-densities of continuous actions;
* probability-domain maps (``logit``, ``l2``, ``tsallis``, ``sinh``, ``tanh``) need pi in (0, 1).
  For l >= LOGP_MAX (a density above 1, or a probability within 1e-6 of one) they are evaluated at
  LOGP_MAX: the value saturates and the gradient through that pair is zero there. With
  ``squash=True`` (the objectives' ``squash_density`` option) they are evaluated at
  p = d / (1 + d), d = e^l, instead: log p = logsigmoid(l) and log(1 - p) = logsigmoid(-l) exactly,
  strictly increasing in l everywhere and equal to pi up to pi^2 on long trajectories (so the
  squashed logit is exactly l). Constant offsets of phi^-1 are dropped where the thesis drops them
  (they cancel in every MPO objective, which uses differences of u).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from .errors import ConfigError, nearest
from .numerics import prob_logs, safe_exp


@dataclass(frozen=True)
class _MapDef:
    potential: str  # phi, for the docs and ``mpo objectives``
    mirror_map: str  # h_phi
    probability_domain: bool
    params: Mapping[str, float]  # defaults
    u: Callable[..., Any]  # (xp, log p, log(1 - p) or None, **params) -> phi^-1(p)
    check: Callable[[Mapping[str, float]], str | None] = lambda p: None


def _u_log(xp, l, l1m):
    return l


def _u_logit(xp, l, l1m):
    return l - l1m


def _u_l2(xp, l, l1m):
    return xp.exp(l)


def _u_tsallis(xp, l, l1m, q):
    if q == 1.0:  # the q -> 1 limit is the negative entropy
        return l
    # q/(q-1) p^(q-1); for q < 1 the power of a tiny p is huge: cap the exponent (float32-safe).
    return (q / (q - 1.0)) * safe_exp(xp, (q - 1.0) * l)


def _u_sinh(xp, l, l1m, b):
    return xp.asinh(xp.exp(l - math.log(b)))


def _u_tanh(xp, l, l1m):
    return 0.5 * (l - l1m)  # artanh(2p - 1) = logit(p) / 2


def _u_eps_negentropy(xp, l, l1m, eps):
    if eps == 0.0:
        return l + 1.0
    return xp.logaddexp(l, math.log(eps) + 0.0 * l) + 1.0  # log(p + eps) + 1


def _positive(*names):
    def check(p):
        for n in names:
            if not p[n] > 0:
                return f"{n} must be > 0, got {p[n]!r}"
        return None

    return check


MAPS: dict[str, _MapDef] = {
    "log": _MapDef("phi(x) = e^x", "negative entropy sum p log p (Bregman divergence: KL)", False, {}, _u_log),
    "logit": _MapDef("phi(x) = sigmoid(x)", "sum p log p + (1-p) log(1-p)", True, {}, _u_logit),
    "l2": _MapDef("phi(x) = x", "squared l2 norm (1/2) sum p^2 (Euclidean distance)", True, {}, _u_l2),
    "tsallis": _MapDef(
        "phi(x) = [max((q-1) x / q, 0)]^(1/(q-1))", "negative Tsallis entropy sum p log_q p", True,
        {"q": 2.0}, _u_tsallis, _positive("q"),
    ),
    "sinh": _MapDef(
        "phi(x) = b sinh(x)", "hyperbolic entropy sum p asinh(p/b) - sqrt(p^2 + b^2)", True,
        {"b": 1.0}, _u_sinh, _positive("b"),
    ),
    "tanh": _MapDef(
        "phi(x) = tanh(x)/2 + 1/2", "(1/2) sum (2p-1) atanh(2p-1) + (1/2) log p(1-p)", True, {}, _u_tanh
    ),
    "eps_negentropy": _MapDef(
        "phi(x) = e^(x-1) - eps", "sum (p+eps) log(p+eps) - (1+eps) log(1+eps)", False,
        {"eps": 0.01}, _u_eps_negentropy,
        lambda p: None if p["eps"] >= 0 else f"eps must be >= 0, got {p['eps']!r}",
    ),
}


@dataclass(frozen=True)
class MirrorMap:
    """A named mirror map u(l) = phi^-1(exp(l)) with its parameters (e.g. ``tsallis`` with q)."""

    name: str
    params: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        if self.name not in MAPS:
            raise ConfigError(
                f"unknown mirror map {self.name!r}; known: {', '.join(MAPS)}.{nearest(self.name, MAPS)}"
            )
        d = MAPS[self.name]
        unknown = set(self.params) - set(d.params)
        if unknown:
            k = sorted(unknown)[0]
            raise ConfigError(
                f"mirror map {self.name!r} has no parameter {k!r}; it takes "
                f"{', '.join(d.params) or 'none'}.{nearest(k, d.params)}"
            )
        for k, v in self.params.items():  # a number, not text or a truth value: float("1.5") would pass
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ConfigError(f"mirror map {self.name!r}: parameter {k!r} must be a finite number, got {v!r} "
                                  f"(write it unquoted, e.g. {k}: {d.params[k]})")
        resolved = {k: float(self.params.get(k, v)) for k, v in d.params.items()}
        problem = d.check(resolved)
        if problem:
            raise ConfigError(f"mirror map {self.name!r}: {problem}")
        object.__setattr__(self, "params", resolved)

    @property
    def probability_domain(self) -> bool:
        return MAPS[self.name].probability_domain

    def __call__(self, xp, logp, squash: bool = False):
        if self.probability_domain:
            lp, l1mp = prob_logs(xp, logp, squash)
            return MAPS[self.name].u(xp, lp, l1mp, **self.params)
        return MAPS[self.name].u(xp, logp, None, **self.params)

    def to_dict(self) -> dict:
        return {"name": self.name, **self.params} if self.params else {"name": self.name}

    def describe(self) -> str:
        args = ", ".join(f"{k}={v:g}" for k, v in self.params.items())
        return f"{self.name}({args})" if args else self.name


def list_mirror_maps() -> list[str]:
    return list(MAPS)
