"""The policy network's JAX derivatives, written out (``jax_rules``): the dense layer, the swish and the
Gaussian log-density. Their values are ``bench_mujoco.policy``'s formulas bit for bit."""

from __future__ import annotations

import functools

from .policy import _dense, _normal_logpdf_value, _scale_and_z, _swish_value


@functools.cache
def jax_rules():
    """The dense layer, the swish and the Gaussian log-density for JAX, with their derivatives
    written out.

    The values are the functions above, bit for bit. The derivatives are the textbook ones
    (swish' = sigma + swish (1 - sigma); d/dloc = z / scale, d/ds = (z^2 - 1) / scale * sigma(s)),
    which XLA:CPU runs faster than what autodiff makes of ``logaddexp`` and ``tanh`` (docs/discovery.md,
    "The inner loop", has the measurements; tests/test_bench_policy.py checks them against autodiff). The
    head's rule is reverse mode (``custom_vjp``: its cotangent is one concatenation, where a
    transposed forward rule makes XLA:CPU recompute the head inside a slow pad fusion), so
    ``jax.jvp`` through ``log_prob`` is refused; nothing here uses forward mode.

    The dense layer's kernel gradient x^T g is the same contraction autodiff writes, over the rows
    flattened to one axis behind a unit batch axis. Autodiff contracts over the (trajectory, step)
    axes as they come, and XLA:CPU then copies each layer's cotangent transposed and runs a slower
    contraction. Written this way the copies are gone and the trained weights are the same bits."""
    import types

    import jax
    import jax.numpy as jnp

    @jax.custom_jvp
    def swish(x):
        return _swish_value(jnp, x)

    @swish.defjvp
    def _swish_jvp(primals, tangents):
        (x,), (dx,) = primals, tangents
        sig = 0.5 * (1.0 + jnp.tanh(0.5 * x))
        y = x * sig
        return y, dx * (sig + y * (1.0 - sig))

    @functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
    def normal_logpdf(out, raw_action, min_std):
        a = raw_action.shape[-1]
        return _normal_logpdf_value(jnp, out[..., :a], out[..., a:], raw_action, min_std)

    def _fwd(out, raw_action, min_std):
        a = raw_action.shape[-1]
        loc, s = out[..., :a], out[..., a:]
        scale, z = _scale_and_z(jnp, loc, s, raw_action, min_std)
        return -0.5 * z * z - jnp.log(scale), (z / scale, (z * z - 1.0) / scale * jax.nn.sigmoid(s))

    def _bwd(min_std, residuals, g):
        d_loc, d_s = residuals
        return jnp.concatenate([g * d_loc, g * d_s], -1), -g * d_loc

    normal_logpdf.defvjp(_fwd, _bwd)

    @jax.custom_vjp
    def dense(x, kernel, bias):
        return _dense(x, kernel, bias)

    def _dense_fwd(x, kernel, bias):
        return _dense(x, kernel, bias), (x, kernel)

    def _dense_bwd(residuals, g):
        x, kernel = residuals
        rows_x = x.reshape(1, -1, x.shape[-1])  # (1, rows, in): the unit axis is what XLA:CPU needs
        rows_g = g.reshape(1, -1, g.shape[-1])
        d_kernel = jnp.einsum("crk,crj->ckj", rows_x, rows_g)[0]
        return g @ kernel.T, d_kernel, rows_g.sum((0, 1))

    dense.defvjp(_dense_fwd, _dense_bwd)

    return types.SimpleNamespace(dense=dense, swish=swish, normal_logpdf=normal_logpdf)
