"""A family of objectives indexed by one flat vector: what an evolution strategy searches.

    space = SearchSpace.coefficients(mpo.objective("cpo", alpha=1.0, beta=0.1), ("alpha", "beta"))
    space = SearchSpace.learned("orpo", learn=("psi", "phi_inv"), hidden=18, lam=0.1)
    x0 = space.x0                      # the starting objective's coordinates
    obj = space.at(theta)              # theta may be a JAX tracer: one program for a whole population
    found = space.objective(mean)      # a validated, saveable objective (``mpo.save_objective``)

Two kinds of space:

* ``learned``: the learned g, psi and phi^-1 of ``mpo.learned_objective`` (the thesis's search space,
  section 3 of the MPO chapter); the coordinates are the networks' raw parameters (``flat_params``).
* ``coefficients``: some numeric hyper-parameters of a named objective, e.g. CPO's alpha and beta,
  the family the thesis's own 1S search with g = log sigmoid converged to. Positive and non-negative
  hyper-parameters are searched as their logarithm (so every candidate is valid and a perturbation is
  a relative change); real ones as themselves.

``at`` builds the objective without validating the traced values (a tracer has no value to check);
``objective`` validates a concrete point, so what is saved is an ordinary objective.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, nearest
from .learned_objective import flat_params, learned_objective, learned_parts, with_flat_params
from .objectives import Objective

LOG_KINDS = ("positive", "nonneg")  # hyper-parameter kinds searched in log space


@dataclass(frozen=True)
class SearchSpace:
    kind: str  # "learned" | "coefficients"
    base: Objective  # the objective at x0; its class fixes needs_reference, two_step, ...
    names: tuple = ()  # coefficients: the hyper-parameters searched, in order

    @classmethod
    def learned(cls, init: str, learn=None, hidden: int = 126, seed: int = 0, **kwargs) -> "SearchSpace":
        return cls("learned", learned_objective(init, learn, hidden, seed, **kwargs))

    @staticmethod
    def startable(base: Objective) -> list[str]:
        """The hyper-parameters a coefficient space can search from ``base``'s values: the numeric
        ones, a positive or non-negative one only above 0 (it is searched as its logarithm)."""
        return [k for k, d in base.spec.params.items()
                if d.kind == "real" or (d.kind in LOG_KINDS and base.params[k] > 0)]

    @classmethod
    def coefficients(cls, base: Objective, names) -> "SearchSpace":
        names = tuple(names)
        if not names:
            raise ConfigError("a coefficient space needs at least one hyper-parameter to search")
        for n in names:
            decl = base.spec.params.get(n)
            if decl is None or decl.kind not in ("real", *LOG_KINDS):
                numeric = [k for k, d in base.spec.params.items() if d.kind in ("real", *LOG_KINDS)]
                raise ConfigError(f"objective {base.name!r} has no numeric hyper-parameter {n!r}; its numeric ones are "
                                  f"{', '.join(numeric) or 'none'}.{nearest(n, numeric)}")
            if decl.kind in LOG_KINDS and not base.params[n] > 0:
                raise ConfigError(f"{n} starts at {base.params[n]}: it is searched in log space, so start above 0")
        if len(set(names)) != len(names):
            raise ConfigError(f"coefficients: {list(names)} names a hyper-parameter twice")
        return cls("coefficients", base, names)

    @property
    def x0(self) -> np.ndarray:
        if self.kind == "learned":
            return flat_params(self.base)
        return np.array([self._to_coord(n, self.base.params[n]) for n in self.names], np.float64)

    @property
    def dim(self) -> int:
        return int(self.x0.shape[0])

    @property
    def two_step(self) -> bool:
        return self.base.two_step

    def _to_coord(self, name, value):
        return math.log(value) if self.base.spec.params[name].kind in LOG_KINDS else float(value)

    def values(self, theta) -> dict:
        """coefficients: {hyper-parameter: value} at ``theta`` (any array type)."""
        xp = _namespace(theta)
        return {n: (xp.exp(theta[i]) if self.base.spec.params[n].kind in LOG_KINDS else theta[i])
                for i, n in enumerate(self.names)}

    def at(self, theta) -> Objective:
        """The objective at ``theta`` (may be traced); not validated."""
        if self.kind == "learned":
            return with_flat_params(self.base, theta)
        if int(np.shape(theta)[0]) != len(self.names):
            raise ConfigError(f"theta has length {np.shape(theta)[0]}, the space has {len(self.names)} coefficients")
        obj = object.__new__(Objective)  # skips _resolve, which needs concrete numbers
        object.__setattr__(obj, "name", self.base.name)
        object.__setattr__(obj, "params", {**self.base.params, **self.values(theta)})
        return obj

    def objective(self, theta) -> Objective:
        """The validated objective at a concrete ``theta`` (what a search saves)."""
        theta = np.asarray(theta, np.float64)
        if self.kind == "learned":
            return with_flat_params(self.base, theta)
        return self.base.replace(**{n: float(v) for n, v in self.values(theta).items()})

    def describe(self, theta=None) -> str:
        if self.kind == "learned":
            return f"{self.base.name} with learned {', '.join(learned_parts(self.base))} ({self.dim} parameters)"
        vals = self.values(np.asarray(self.x0 if theta is None else theta, np.float64))
        return f"{self.base.name}(" + ", ".join(f"{k}={float(v):.4g}" for k, v in vals.items()) + ")"


def _namespace(x):
    if isinstance(x, np.ndarray):
        return np
    import array_api_compat

    return array_api_compat.array_namespace(x)
