"""Numerically safe primitives written once for NumPy, JAX and PyTorch.

Every function takes the array namespace ``xp`` of its inputs (``array_api_compat.array_namespace``)
so the caller's framework computes values and gradients (torch autograd, ``jax.grad``) and
``jax.jit``/``jax.vmap`` trace through. No framework is imported here.

Gradient safety: ``where(c, f(x), g(x))`` differentiates both branches, so a branch that is
infinite where it is not selected poisons the gradient with NaN. Each function below feeds every
branch an input on which it is finite (the "double where").
"""

from __future__ import annotations

import array_api_compat

# Probability-domain transforms (logit, p, p^(q-1), ...) need log p < 0. Log-likelihoods at or above
# LOGP_MAX (p >= 1 - 1e-6: a density above 1 with continuous actions, or a sequence of probability
# one) are clipped to it, which keeps values and gradients finite in float32.
LOGP_MAX = -1e-6

# Arguments of exp are capped here so float32 never overflows (exp(80) ~ 5.5e34 < 3.4e38).
EXP_MAX = 80.0


def namespace(*arrays):
    """The array namespace shared by the given arrays (None entries ignored)."""
    return array_api_compat.array_namespace(*[a for a in arrays if a is not None])


def softplus(xp, x):
    """log(1 + e^x) = logaddexp(x, 0), exact for all x, gradient sigmoid(x) everywhere.

    Not max(x, 0) + log1p(e^-|x|): its value is the same, but JAX splits the gradient of max and of
    |x| at a tie differently from torch, and in JAX the two halves cancel at x = 0, so a DPO stage
    that starts at its reference (every margin 0) would get a zero gradient and never move."""
    return xp.logaddexp(x, 0.0 * x)


def logsigmoid(xp, x):
    """log sigmoid(x) = -softplus(-x); never log(0), gradient sigmoid(-x) everywhere."""
    return -softplus(xp, -x)


def sigmoid(xp, x):
    """sigmoid(x) = exp(logsigmoid(x)), stable for large |x|."""
    return xp.exp(logsigmoid(xp, x))


def clip_logp(xp, logp):
    """Log-likelihood clipped to LOGP_MAX for probability-domain transforms (see module doc)."""
    return xp.minimum(logp, LOGP_MAX)


def log1mexp(xp, logp):
    """log(1 - e^l) for l < 0 (Maechler 2012): log(-expm1(l)) near 0, log1p(-e^l) further out.

    Inputs are clipped to LOGP_MAX first, so the result is finite for every real input.
    """
    l = clip_logp(xp, logp)
    near_zero = l > -0.6931471805599453
    # Each branch receives an input on which it is finite, so both branches have finite gradients.
    l_near = xp.where(near_zero, l, -1.0)
    l_far = xp.where(near_zero, -1.0, l)
    return xp.where(near_zero, xp.log(-xp.expm1(l_near)), xp.log1p(-xp.exp(l_far)))


def prob_logs(xp, logp, squash: bool = False):
    """(log p, log(1 - p)) of the probability a probability-domain transform sees.

    clip (default): p = min(pi, e^LOGP_MAX), so a density above 1 saturates (zero gradient there).
    squash: p = d / (1 + d) with d = e^l, i.e. log p = logsigmoid(l) and log(1 - p) = logsigmoid(-l),
    both exact, strictly increasing (decreasing) in l for every real l, and log p = l up to e^l on
    long trajectories.
    """
    if squash:
        return logsigmoid(xp, logp), logsigmoid(xp, -logp)
    lp = clip_logp(xp, logp)
    return lp, log1mexp(xp, lp)


def logit_from_logp(xp, logp, squash: bool = False):
    """logit(p) = log p - log(1 - p) written in terms of l = log p (no exp that can underflow)."""
    lp, l1mp = prob_logs(xp, logp, squash)
    return lp - l1mp


def safe_log(xp, p):
    """log p for p >= 0, with -inf exactly at p = 0 and a finite gradient everywhere (the double where:
    the log never sees the 0, so its derivative is not inf times 0)."""
    pos = p > 0
    return xp.where(pos, xp.log(xp.where(pos, p, 1.0)), -float("inf"))


def safe_exp(xp, x):
    """exp(x) with its argument capped at EXP_MAX, so float32 never overflows."""
    return xp.exp(xp.minimum(x, EXP_MAX))


def as_float(xp, x, like):
    """x (a Python number or any array) as an array of ``like``'s dtype (and device, for torch)."""
    if array_api_compat.is_torch_array(like):
        if array_api_compat.is_torch_array(x):
            return x.to(dtype=like.dtype, device=like.device)  # keeps autograd
        return xp.asarray(x, dtype=like.dtype, device=like.device)
    return xp.asarray(x, dtype=like.dtype)


def stop_gradient(x):
    """x with no gradient flowing back, in x's own framework (NumPy: x itself)."""
    if array_api_compat.is_torch_array(x):
        return x.detach()
    if array_api_compat.is_jax_array(x):
        import jax  # only reached when the caller already uses JAX

        return jax.lax.stop_gradient(x)
    return x
