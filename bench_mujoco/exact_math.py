"""The policy network in float64 with IEEE-754 basic operations only, in a fixed order: the same bits on
every machine (``forward_reproducible``; the native engine's datasets and evaluation run it).

numpy's ``tanh``/``exp`` and OpenBLAS's ``x @ W`` pick their SIMD loop or BLAS kernel per CPU and differ in
the last bit between machines, and MuJoCo's chaotic rollouts grow such a bit into different episodes, so
the datasets and returns of one recipe differed between two machines of the same kind (docs/bench.md,
"Reproducibility"). Basic operations are correctly rounded on every IEEE-754 machine."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from .policy import PolicyConfig


# -- the same network, bit-reproducible on every machine (numpy, float64) --------------------------------
#
# Only operations that IEEE 754 rounds correctly (+, -, *, /, rint, ldexp, frexp, comparisons) appear
# below, each its own numpy call (so no compiler can fuse a multiply and an add), in an order fixed by
# the code. numpy's tanh/exp and OpenBLAS's matrix product are not like that: their result depends on
# which SIMD loop or BLAS kernel the CPU selects (measured: OPENBLAS_CORETYPE=Sandybridge or
# NPY_DISABLE_CPU_FEATURES=AVX2,FMA3 change the last bits, and a dataset's returns by hundreds).
# Accuracy: within a few units in the last place of numpy's functions (tests/test_bench_reproducibility.py).

_LN2_HI = 6.93147180369123816490e-01  # fdlibm's split of log(2): k * _LN2_HI is exact for |k| < 2**20
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00
_SQRT_HALF = 0.70710678118654752440
_EXP_TAYLOR = tuple(1.0 / math.factorial(i) for i in range(15))  # exp(r), |r| <= log(2)/2: error < 1e-17
_LOG_SERIES = tuple(1.0 / (2 * i + 1) for i in range(12))  # log(m) = 2 s sum z^i / (2i + 1), z = s^2 <= 0.03


def exp_reproducible(x: np.ndarray) -> np.ndarray:
    """exp(x), float64, the same bits on every IEEE-754 machine (x is clipped to [-745.2, 709.78])."""
    x = np.clip(np.asarray(x, np.float64), -745.2, 709.78)
    k = np.rint(x * _INV_LN2)
    r = x - k * _LN2_HI
    r -= k * _LN2_LO
    p = np.full_like(r, _EXP_TAYLOR[-1])
    for c in _EXP_TAYLOR[-2::-1]:
        p *= r
        p += c
    return np.ldexp(p, k.astype(np.int32))


def _log_reproducible(u: np.ndarray) -> np.ndarray:
    """log(u) for positive, normal float64 u."""
    m, e = np.frexp(u)
    small = m < _SQRT_HALF
    m = np.where(small, m * 2.0, m)  # m in [sqrt(1/2), sqrt(2))
    e = (e - small).astype(np.float64)
    f = m - 1.0  # exact (Sterbenz)
    s = f / (2.0 + f)
    z = s * s
    p = np.full_like(z, _LOG_SERIES[-1])
    for c in _LOG_SERIES[-2::-1]:
        p *= z
        p += c
    return e * _LN2_HI + (e * _LN2_LO + 2.0 * s * p)


def log1p_reproducible(y: np.ndarray) -> np.ndarray:
    """log(1 + y) for y >= 0 (float64; the rounding of 1 + y corrected to first order)."""
    y = np.asarray(y, np.float64)
    u = 1.0 + y
    return _log_reproducible(u) + (y - (u - 1.0)) / u


def tanh_reproducible(x: np.ndarray) -> np.ndarray:
    """tanh(x) = sign(x) (1 - e) / (1 + e), e = exp(-2|x|): absolute error about 1e-16."""
    x = np.asarray(x, np.float64)
    e = exp_reproducible(-2.0 * np.abs(x))
    return np.copysign((1.0 - e) / (1.0 + e), x)


def softplus_reproducible(x: np.ndarray) -> np.ndarray:
    """log(1 + exp(x)) = max(x, 0) + log1p(exp(-|x|))."""
    x = np.asarray(x, np.float64)
    return np.maximum(x, 0.0) + log1p_reproducible(exp_reproducible(-np.abs(x)))


def dense_reproducible(x: np.ndarray, kernel: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """``bias + x @ kernel`` summed in a fixed order (bias, then inputs 0, 1, ...), without BLAS.

    ``x`` (n, k); ``kernel`` (k, m) shared by all rows, or (n, k, m) and ``bias`` (n, m) per row (many
    agents in one batch). A row gets the same bits either way."""
    out = np.array(np.broadcast_to(bias, (x.shape[0], kernel.shape[-1])), dtype=np.float64)
    tmp = np.empty_like(out)
    for i in range(kernel.shape[-2]):
        np.multiply(x[:, i, None], kernel[..., i, :], out=tmp)
        out += tmp
    return out


def forward_reproducible(params: Mapping[str, np.ndarray], obs: np.ndarray, config: PolicyConfig,
                         noise: np.ndarray | None = None):
    """``act(np, params, obs, config, noise)`` for obs (n, obs_size), the same bits on every machine.

    ``params``: float64 tensors of one agent, or of one agent per row (a leading axis of n)."""
    x = np.asarray(obs, np.float64)
    if config.normalize_observations:
        x = (x - params["normalizer/mean"]) / params["normalizer/std"]
    n = len(config.hidden)
    for i in range(n + 1):
        x = dense_reproducible(x, params[f"policy/hidden_{i}/kernel"], params[f"policy/hidden_{i}/bias"])
        if i < n:
            x = 0.5 * x * (1.0 + tanh_reproducible(0.5 * x))  # swish, as _swish
    loc, s = x[:, : config.action_size], x[:, config.action_size:]
    if noise is None:
        raw = loc
    else:
        raw = loc + (softplus_reproducible(s) + config.min_std) * noise
    return tanh_reproducible(raw), raw
