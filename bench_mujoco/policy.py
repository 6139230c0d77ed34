"""The bench's policy network: brax PPO's default network and its config, for any array namespace.

Network (``brax.training.agents.ppo.networks.make_ppo_networks`` defaults):
    obs -> (obs - mean) / std                     observation normaliser (brax running statistics)
        -> Dense(32) swish x 4 -> Dense(2 * act)  policy MLP, layers named hidden_0 .. hidden_4
    loc, s = split(logits); scale = softplus(s) + 0.001
    raw action u ~ Normal(loc, scale); action = tanh(u)        (tanh-squashed normal)
    deterministic action = tanh(loc)
    log pi(a | obs) = sum_i [log N(u_i; loc_i, scale_i) - log(1 - tanh(u_i)^2)], with u = atanh(a)
    (brax's form of the Jacobian: 2 (log 2 - u - softplus(-2u)); datasets store u to avoid atanh(+-1)).

Every function takes the array namespace ``xp`` (numpy or jax.numpy), so the native engine evaluates
the same network in numpy as JAX trains. Beside it, one job per module:

    policy_jax.py      the JAX derivatives written out (the training's speed; values bit for bit these)
    exact_math.py      the same network in float64 with IEEE-754 basic operations only: the same bits on
                       every machine (the native engine's datasets and evaluation)
    numpy_policies.py  ``NumpyPolicy`` and ``StackedPolicy``: the native engine's policies
    checkpoint.py      the checkpoint folder (policy.safetensors, manifest.json; no pickle)
    brax_params.py     to and from brax PPO's parameter trees
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

from mpo.errors import FileFormatError

MIN_STD = 0.001  # brax NormalTanhDistribution's min_std


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    obs_size: int
    action_size: int
    hidden: tuple = (32, 32, 32, 32)
    activation: str = "swish"
    distribution: str = "tanh_normal"
    min_std: float = MIN_STD
    normalize_observations: bool = True

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "PolicyConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise FileFormatError(f"policy config has unknown keys {sorted(unknown)}; expected {sorted(known)}")
        d = dict(d)
        d["hidden"] = tuple(d.get("hidden", cls.hidden))
        return cls(**d)

    def layer_shapes(self) -> list[tuple[int, int]]:
        sizes = [self.obs_size, *self.hidden, 2 * self.action_size]
        return list(zip(sizes[:-1], sizes[1:]))


# -- the network, for any array namespace --------------------------------------------------------------


def _swish(xp, x):
    if xp is not np:
        return jax_rules().swish(x)
    return _swish_value(xp, x)


def _swish_value(xp, x):
    return 0.5 * x * (1.0 + xp.tanh(0.5 * x))  # = x * sigmoid(x), without exp overflow


def _softplus(xp, x):
    return xp.logaddexp(x, 0.0 * x)


def logits(xp, params: Mapping[str, Any], obs, config: PolicyConfig):
    """The policy network's output (..., 2 * action_size) for observations (..., obs_size)."""
    x = obs
    if config.normalize_observations:
        x = (x - params["normalizer/mean"]) / params["normalizer/std"]
    n = len(config.hidden)
    dense = _dense if xp is np else jax_rules().dense
    for i in range(n + 1):
        x = dense(x, params[f"policy/hidden_{i}/kernel"], params[f"policy/hidden_{i}/bias"])
        if i < n:
            x = _swish(xp, x)
    return x


def _dense(x, kernel, bias):
    return x @ kernel + bias


def loc_scale(xp, params, obs, config: PolicyConfig):
    out = logits(xp, params, obs, config)
    loc, s = out[..., : config.action_size], out[..., config.action_size:]
    return loc, _softplus(xp, s) + config.min_std


def act(xp, params, obs, config: PolicyConfig, noise=None):
    """Actions in [-1, 1]: ``tanh(loc)`` when ``noise`` is None, else ``tanh(loc + scale * noise)``
    with ``noise`` standard normal of shape (..., action_size). Returns (action, raw_action)."""
    loc, scale = loc_scale(xp, params, obs, config)
    raw = loc if noise is None else loc + scale * noise
    return xp.tanh(raw), raw


def log_prob(xp, params, obs, raw_action, config: PolicyConfig):
    """log pi(tanh(raw_action) | obs), summed over action dimensions (brax's formula)."""
    out = logits(xp, params, obs, config)
    loc, s = out[..., : config.action_size], out[..., config.action_size:]
    if xp is np:
        normal = _normal_logpdf_value(xp, loc, s, raw_action, config.min_std)
    else:
        normal = jax_rules().normal_logpdf(out, raw_action, config.min_std)
    normal = normal - 0.5 * np.log(2.0 * np.pi)
    log_det = 2.0 * (np.log(2.0) - raw_action - _softplus(xp, -2.0 * raw_action))
    return xp.sum(normal - log_det, axis=-1)


def _normal_logpdf_value(xp, loc, s, raw_action, min_std):
    """log N(raw_action; loc, scale) + log sqrt(2 pi), with scale = softplus(s) + min_std."""
    scale, z = _scale_and_z(xp, loc, s, raw_action, min_std)
    return -0.5 * z * z - xp.log(scale)


def _scale_and_z(xp, loc, s, raw_action, min_std):
    scale = _softplus(xp, s) + min_std
    return scale, (raw_action - loc) / scale


def init_params(config: PolicyConfig, seed: int = 0) -> dict[str, np.ndarray]:
    """Random parameters (lecun-uniform kernels, zero biases, identity normaliser), as brax initialises."""
    rng = np.random.default_rng(seed)
    out = {"normalizer/mean": np.zeros(config.obs_size, np.float32),
           "normalizer/std": np.ones(config.obs_size, np.float32)}
    for i, (fan_in, fan_out) in enumerate(config.layer_shapes()):
        lim = np.sqrt(3.0 / fan_in)
        out[f"policy/hidden_{i}/kernel"] = rng.uniform(-lim, lim, (fan_in, fan_out)).astype(np.float32)
        out[f"policy/hidden_{i}/bias"] = np.zeros(fan_out, np.float32)
    return out



def check_params(params: Mapping[str, np.ndarray], config: PolicyConfig, source: str = "policy") -> None:
    expected = {"normalizer/mean": (config.obs_size,), "normalizer/std": (config.obs_size,)}
    for i, (a, b) in enumerate(config.layer_shapes()):
        expected[f"policy/hidden_{i}/kernel"] = (a, b)
        expected[f"policy/hidden_{i}/bias"] = (b,)
    missing = sorted(set(expected) - set(params))
    extra = sorted(set(params) - set(expected))
    if missing or extra:
        raise FileFormatError(f"{source}: tensors do not match the policy config: missing {missing}, unexpected {extra}")
    for k, shape in expected.items():
        if tuple(np.shape(params[k])) != shape:
            raise FileFormatError(f"{source}: tensor {k} has shape {tuple(np.shape(params[k]))}, expected {shape}")


def jax_rules():
    from .policy_jax import jax_rules as rules

    return rules()
