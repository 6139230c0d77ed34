"""The piecewise-linear omega-potential phi_psi that chapter 4 learns for AMPO (section 3.2, L10515-10546).

    phi_psi(x) = 0 for x <= 0,   linear between the knots   phi_psi(c_j) = j / n,   1 beyond c_n,
    with c_0 = 0 and c_j = psi_1 + ... + psi_j   (psi in R^n_+).

Written as a sum of n ramps, phi_psi(x) = (1/n) sum_j clip((x - c_{j-1}) / psi_j, 0, 1), and its inverse
on [0, 1] as phi_psi^-1(p) = sum_j psi_j clip(n p - (j - 1), 0, 1): no search over segments, the same
code in NumPy and JAX, and psi may be a traced array (a member of an evolution strategy's population,
vmapped). phi_psi is only non-decreasing and saturates at 1; Appendix B.2 (L10950-11010) shows that the
increasing potential equal to e^x - 1 below 0 and to x above c_n gives the same policies and the same
eq. (14) along AMPO's path, so AMPO runs with phi_psi as it is. Its exact zeros: phi_psi^-1(0) = 0.

The thesis's initialisation "approximates the negative entropy" (footnote L10734): psi_1 proportional
to 3 log 10 and psi_i to log(i / (i - 1)), so c_j = s (3 log 10 + log j), the negative entropy's
phi^-1(j / n) = log(j / n) up to a constant at scale s = 1 (``initial_psi``). Neither n nor the
constant of proportionality is given; n = 16 and s = 1 are this project's defaults.

The search runs in log space, psi = exp(theta) (``psi_of``): every member of the population is then a
valid map, whatever the strategy samples (evosax does not constrain), and sigma is relative.

A map file (``save_map`` / ``load_map``) is JSON: ``{"format": "mpo.rl.piecewise_linear/1", "psi": [...],
...}`` with whatever provenance the writer adds; an AMPO row uses it as ``mirror_map: {file: PATH}``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..errors import ConfigError
from ..numerics import namespace, safe_log

FORMAT = "mpo.rl.piecewise_linear/1"
NAME = "piecewise_linear"


class PiecewiseLinearPotential(NamedTuple):
    """phi_psi with segment widths ``psi`` (n,), all > 0; the interface ``projections.project`` uses.
    A NamedTuple, so a traced psi passes through ``jax.jit`` and ``jax.vmap`` as an ordinary argument."""

    psi: Any

    name = NAME
    exact_method = None  # no closed form here: Algorithm 3's bisection
    phi_inv_zero = 0.0  # phi_psi^-1(0): exact zeros below c_0 = 0
    exact_zeros = True

    @property
    def pieces(self) -> int:
        return self.psi.shape[-1]

    def _knots(self):
        xp = namespace(self.psi)
        return xp.cumulative_sum(self.psi, axis=-1, include_initial=True)  # c_0 = 0, ..., c_n

    def phi(self, z):
        """phi_psi(z) in [0, 1], on any array z (the ramps broadcast over a new last axis)."""
        xp = namespace(z, self.psi)
        c = self._knots()
        ramps = xp.clip((z[..., None] - c[:-1]) / self.psi, 0.0, 1.0)
        return xp.sum(ramps, axis=-1) / self.pieces

    def policy(self, z):
        """sigma(phi_psi(z)) = phi_psi(z): it is never negative."""
        return self.phi(z)

    def log_policy(self, z):
        return safe_log(namespace(z, self.psi), self.phi(z))

    def phi_inv(self, p):
        """phi_psi^-1(p) for p in [0, 1]: the knot abscissas interpolated linearly."""
        xp = namespace(p, self.psi)
        steps = xp.arange(self.pieces, dtype=self.psi.dtype)
        return xp.sum(self.psi * xp.clip(self.pieces * p[..., None] - steps, 0.0, 1.0), axis=-1)

    def phi_inv_at(self, probs):
        """phi_psi^-1 at given probabilities (the bisection's bracket), in psi's namespace."""
        xp = namespace(self.psi)
        return self.phi_inv(xp.asarray(np.asarray(probs, dtype=np.float64), dtype=self.psi.dtype))

    def describe(self) -> str:
        return f"piecewise_linear(n={self.pieces})"


def initial_psi(pieces: int = 16, scale: float = 1.0) -> np.ndarray:
    """The thesis's start: psi_1 = s 3 log 10, psi_i = s log(i / (i - 1)) (footnote L10734)."""
    if not (isinstance(pieces, int) and pieces >= 2):
        raise ConfigError(f"pieces: expected an integer >= 2, got {pieces!r}")
    if not scale > 0:
        raise ConfigError(f"scale: expected a number > 0, got {scale!r}")
    i = np.arange(2, pieces + 1, dtype=np.float64)
    return scale * np.concatenate([[3.0 * math.log(10.0)], np.log(i / (i - 1.0))])


def psi_of(theta):
    """The search's coordinates to segment widths: psi = exp(theta) > 0."""
    return namespace(theta).exp(theta)


def theta_of(psi) -> np.ndarray:
    return np.log(np.asarray(psi, dtype=np.float64))


def check_psi(psi, where: str = "psi") -> np.ndarray:
    arr = np.asarray(psi, dtype=np.float64) if isinstance(psi, (list, tuple, np.ndarray)) else None
    if arr is None or arr.ndim != 1 or arr.size < 2 or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise ConfigError(f"{where}: expected a list of at least 2 finite numbers > 0 (segment widths), got {psi!r}")
    return arr


def from_spec(spec) -> PiecewiseLinearPotential:
    """``{name: piecewise_linear, psi: [...]}``, ``{name: piecewise_linear, pieces: n[, scale: s]}`` (the
    thesis's start) or ``{file: PATH}`` (a map file)."""
    d = dict(spec)
    if "file" in d:
        if set(d) != {"file"}:
            raise ConfigError(f"a mirror map from a file takes only 'file', got {sorted(d)}")
        return PiecewiseLinearPotential(load_map(d["file"]))
    d.pop("name", None)
    if "psi" in d:
        if set(d) != {"psi"}:
            raise ConfigError(f"piecewise_linear: give psi or pieces (and scale), not both; got {sorted(d)}")
        return PiecewiseLinearPotential(check_psi(d["psi"]))
    unknown = set(d) - {"pieces", "scale"}
    if unknown:
        raise ConfigError(f"piecewise_linear: unknown parameter(s) {sorted(unknown)}; it takes psi, or pieces and scale")
    return PiecewiseLinearPotential(initial_psi(d.get("pieces", 16), d.get("scale", 1.0)))


def save_map(path, psi, **provenance) -> Path:
    """Write a map file atomically; ``provenance`` (where it was learned, the search's settings) goes beside psi."""
    from .map_files import write

    psi = check_psi(list(np.asarray(psi, dtype=np.float64)))
    return write(path, FORMAT, "psi", psi, pieces=int(psi.size), **provenance)


def load_map(path) -> np.ndarray:
    """psi from a map file, checked (format, finite positive widths), or a ConfigError naming the file."""
    from .map_files import read

    return read(path, FORMAT, "psi", lambda v: None if v.size >= 2 and np.all(v > 0) else
                "expected at least 2 finite numbers > 0 (segment widths)",
                "`mpo rl` with method ampo_search: <run folder>/search/<env>/map.json")


__all__ = ["PiecewiseLinearPotential", "initial_psi", "psi_of", "theta_of", "from_spec", "save_map", "load_map"]
