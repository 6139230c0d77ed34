"""The policy's tensors to and from brax PPO's ``(normalizer, policy, value)`` parameter trees (the
experts train with brax's PPO)."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .policy import PolicyConfig, check_params


def from_brax(params, config: PolicyConfig) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """brax PPO's ``(normalizer, policy, value)`` params -> (policy tensors, value tensors), float32."""
    normalizer, policy, value = params[0], params[1], (params[2] if len(params) > 2 else None)
    out = {"normalizer/mean": np.asarray(normalizer.mean, np.float32),
           "normalizer/std": np.asarray(normalizer.std, np.float32)}
    for name, layer in policy["params"].items():
        out[f"policy/{name}/kernel"] = np.asarray(layer["kernel"], np.float32)
        out[f"policy/{name}/bias"] = np.asarray(layer["bias"], np.float32)
    check_params(out, config)
    vout = {}
    if value is not None:
        for name, layer in value["params"].items():
            vout[f"value/{name}/kernel"] = np.asarray(layer["kernel"], np.float32)
            vout[f"value/{name}/bias"] = np.asarray(layer["bias"], np.float32)
    return out, vout


def to_brax(params: Mapping[str, np.ndarray], config: PolicyConfig, value: Mapping[str, np.ndarray] | None = None,
             count: int = 0):
    """Our tensors -> brax PPO's ``(normalizer, policy, value)`` (value None when absent), as jax arrays.

    ``count``: how many observations the normaliser statistics stand for. brax keeps updating them
    while it trains; a warm start passes the steps the checkpoint was trained for, so that the first
    new batches refine the statistics instead of replacing them."""
    import jax.numpy as jnp

    from . import import_brax

    import_brax()
    from brax.training import types
    from brax.training.acme import running_statistics, specs

    norm = running_statistics.init_state(specs.Array((config.obs_size,), jnp.dtype("float32")))
    mean, std = jnp.asarray(params["normalizer/mean"]), jnp.asarray(params["normalizer/std"])
    norm = norm.replace(mean=mean, std=std)
    if count:
        count = min(int(count), 2**32 - 1)
        norm = norm.replace(count=types.UInt64(hi=jnp.uint32(0), lo=jnp.uint32(count)),
                            summed_variance=std * std * count)
    pol = {"params": {f"hidden_{i}": {"kernel": jnp.asarray(params[f"policy/hidden_{i}/kernel"]),
                                      "bias": jnp.asarray(params[f"policy/hidden_{i}/bias"])}
                      for i in range(len(config.hidden) + 1)}}
    val = None
    if value:
        names = sorted({k.split("/")[1] for k in value}, key=lambda s: int(s.split("_")[1]))
        val = {"params": {n: {"kernel": jnp.asarray(value[f"value/{n}/kernel"]),
                              "bias": jnp.asarray(value[f"value/{n}/bias"])} for n in names}}
    return norm, pol, val
