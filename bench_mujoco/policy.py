"""The bench's policy: brax PPO's default network, in numpy and JAX, and its checkpoint format.

Network (``brax.training.agents.ppo.networks.make_ppo_networks`` defaults):
    obs -> (obs - mean) / std                     observation normaliser (brax running statistics)
        -> Dense(32) swish x 4 -> Dense(2 * act)  policy MLP, layers named hidden_0 .. hidden_4
    loc, s = split(logits); scale = softplus(s) + 0.001
    raw action u ~ Normal(loc, scale); action = tanh(u)        (tanh-squashed normal)
    deterministic action = tanh(loc)
    log pi(a | obs) = sum_i [log N(u_i; loc_i, scale_i) - log(1 - tanh(u_i)^2)], with u = atanh(a)
    (brax's form of the Jacobian: 2 (log 2 - u - softplus(-2u)); datasets store u to avoid atanh(+-1)).

Every function takes the array namespace ``xp`` (numpy or jax.numpy), so the native engine evaluates
the same network in numpy as JAX trains.

The native engine's policies (``NumpyPolicy``, ``StackedPolicy``: datasets and evaluation) do not call
``logits(np, ...)``: they run ``forward_reproducible``, the same network in float64 written with
IEEE-754 basic operations alone (+, -, *, / and exact scalings), in a fixed order. ``x @ W`` through
OpenBLAS and numpy's SIMD ``tanh`` give results that differ in the last bit between CPUs (OpenBLAS
picks its kernel per CPU model, numpy its loops per instruction set) and MuJoCo's chaotic rollouts grow
such a bit into different episodes, so the datasets and returns of one recipe differed between two
machines of the same kind (docs/bench.md, "Reproducibility"). Basic operations are correctly rounded
on every IEEE-754 machine, so this forward pass gives the same bits everywhere.

Checkpoint = a folder:
    policy.safetensors   float32 tensors: normalizer/mean, normalizer/std, policy/hidden_<i>/kernel,
                         policy/hidden_<i>/bias; safetensors metadata holds the network config (JSON)
    value.safetensors    (optional) the PPO value network, for resuming training; not needed to act
    manifest.json        what the policy is: task, training steps, wall time, hardware, seed, returns
                         (docs/bench.md lists the fields)
No pickle anywhere: ``brax.io.model.save_params`` pickles and is not used.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from mpo.errors import FileFormatError

log = logging.getLogger("bench_mujoco.policy")

FORMAT = "mpo-bench-policy/1"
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
        return _jax_rules().swish(x)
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
    dense = _dense if xp is np else _jax_rules().dense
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
        normal = _jax_rules().normal_logpdf(out, raw_action, config.min_std)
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


@functools.cache
def _jax_rules():
    """The dense layer, the swish and the Gaussian log-density for JAX, with their derivatives
    written out.

    The values are the functions above, bit for bit. The derivatives are the textbook ones
    (swish' = sigma + swish (1 - sigma); d/dloc = z / scale, d/ds = (z^2 - 1) / scale * sigma(s)),
    which XLA:CPU runs about twice as fast as what autodiff makes of ``logaddexp`` and ``tanh``
    (``benchmarks/inner_loop.py``; tests/test_bench_policy.py checks them against autodiff). The
    head's rule is reverse mode (``custom_vjp``: its cotangent is one concatenation, where a
    transposed forward rule makes XLA:CPU recompute the head inside a slow pad fusion), so
    ``jax.jvp`` through ``log_prob`` is refused; nothing here uses forward mode.

    The dense layer's kernel gradient x^T g is the same contraction autodiff writes, over the rows
    flattened to one axis behind a unit batch axis. Autodiff contracts over the (trajectory, step)
    axes as they come, and XLA:CPU then copies each layer's cotangent transposed and runs a slower
    contraction: 23% of a pair epoch went to the five kernel gradients and their copies. Written
    this way the copies are gone and the trained weights are the same bits."""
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


class NumpyPolicy:
    """A policy evaluated in numpy, for the native engine: ``policy(obs, rng) -> (action, raw)``.

    The network runs through ``forward_reproducible`` (the same bits on every machine). ``indexed``: it
    is called with the live environments' indices and draws noise for all ``n_envs`` environments at
    every step, so an environment's noise does not depend on which others have ended (pass ``n_envs``;
    without it the noise is drawn for the rows given, as before)."""

    def __init__(self, params: Mapping[str, np.ndarray], config: PolicyConfig, deterministic: bool = False,
                 n_envs: int | None = None):
        self.params = {k: np.asarray(v, dtype=np.float64) for k, v in params.items()}
        self.config = config
        self.deterministic = deterministic
        self.n_envs = n_envs
        self.indexed = n_envs is not None

    def __call__(self, obs: np.ndarray, rng: np.random.Generator | None = None, env_index: np.ndarray | None = None):
        obs = np.asarray(obs, np.float64)
        flat = obs.reshape(-1, obs.shape[-1])
        noise = None
        if not self.deterministic:
            if self.n_envs is not None and env_index is not None:
                noise = rng.standard_normal((self.n_envs, self.config.action_size))[env_index]
            else:
                noise = rng.standard_normal((flat.shape[0], self.config.action_size))
        a, raw = forward_reproducible(self.params, flat, self.config, noise)
        shape = (*obs.shape[:-1], self.config.action_size)
        return a.reshape(shape), raw.reshape(shape)


class StackedPolicy:
    """Many agents in one batch of environments, in numpy: environment ``i`` is run by agent
    ``agent_of[i]``. ``params`` are stacked (leading axis = agent). Called by ``run_episodes`` with
    the indices of the live environments; each row goes through its agent's network
    (``forward_reproducible`` with per-row tensors: the same bits as that agent alone).

    ``noise_of`` (optional): environment -> row of the action noise. By default every environment
    has its own noise; with ``noise_of[i]`` = the episode index of environment ``i``, every agent
    meets the same noise in its j-th episode (common random numbers: what an ES compares), and an
    agent's returns do not depend on how many other agents share the batch."""

    indexed = True

    def __init__(self, params: Mapping[str, np.ndarray], config: PolicyConfig, agent_of: np.ndarray,
                 deterministic: bool = False, noise_of: np.ndarray | None = None):
        self.stacked = {k: np.asarray(v, dtype=np.float64) for k, v in params.items()}
        self.config = config
        self._cached_index, self._cached = None, {}
        self.agent_of = np.asarray(agent_of)
        self.deterministic = deterministic
        self.noise_of = None if noise_of is None else np.asarray(noise_of)

    def __call__(self, obs: np.ndarray, rng: np.random.Generator | None, env_index: np.ndarray):
        noise = None
        if not self.deterministic:
            # one draw for every environment (or noise row), live or not, so an agent's noise does not
            # depend on which other environments have ended
            if self.noise_of is None:
                noise = rng.standard_normal((self.agent_of.size, self.config.action_size))[env_index]
            else:
                rows = rng.standard_normal((int(self.noise_of.max()) + 1, self.config.action_size))
                noise = rows[self.noise_of[env_index]]
        return forward_reproducible(self._rows(env_index), obs, self.config, noise)

    def _rows(self, env_index: np.ndarray) -> dict[str, np.ndarray]:
        """Each live environment's agent's tensors (n, ...), kept until the set of live envs changes."""
        env_index = np.asarray(env_index)
        if self._cached_index is None or not np.array_equal(self._cached_index, env_index):
            who = self.agent_of[env_index]
            self._cached = {k: v[who] for k, v in self.stacked.items()}
            self._cached_index = env_index.copy()
        return self._cached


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


# -- brax interop ------------------------------------------------------------------------------------------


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


# -- checkpoint files ----------------------------------------------------------------------------------------


def save_checkpoint(folder, params: Mapping[str, np.ndarray], config: PolicyConfig, manifest: Mapping | None = None,
                    value: Mapping[str, np.ndarray] | None = None) -> Path:
    """Write ``policy.safetensors`` (+ ``value.safetensors``) and ``manifest.json`` into ``folder``."""
    from safetensors.numpy import save_file

    from mpo.run_folder import write_json_atomic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    check_params(params, config)
    meta = {"format": FORMAT, "config": json.dumps(config.to_dict())}
    tmp = folder / ".policy.safetensors.tmp"
    save_file({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in params.items()}, str(tmp), metadata=meta)
    tmp.replace(folder / "policy.safetensors")
    if value:
        tmp = folder / ".value.safetensors.tmp"
        save_file({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in value.items()}, str(tmp),
                  metadata={"format": FORMAT})
        tmp.replace(folder / "value.safetensors")
    doc = {"format": FORMAT, "policy": config.to_dict(), **(dict(manifest) if manifest else {})}
    write_json_atomic(folder / "manifest.json", doc)
    return folder


def load_checkpoint(path) -> tuple[dict[str, np.ndarray], PolicyConfig, dict]:
    """(params, config, manifest) from a checkpoint folder (or its policy.safetensors)."""
    from safetensors import safe_open

    path = Path(path)
    folder = path.parent if path.suffix == ".safetensors" else path
    file = folder / "policy.safetensors"
    if not file.is_file():
        raise FileFormatError(f"{folder}: no policy.safetensors here; a bench checkpoint is a folder with "
                              f"policy.safetensors and manifest.json (made by `mpo bench experts`)")
    try:
        with safe_open(str(file), framework="numpy") as f:
            meta = f.metadata() or {}
            params = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # safetensors raises its own error types
        raise FileFormatError(f"{file}: not a readable safetensors file ({e})") from None
    if meta.get("format") != FORMAT:
        raise FileFormatError(f"{file}: format {meta.get('format')!r}, expected {FORMAT!r}")
    try:
        config = PolicyConfig.from_dict(json.loads(meta["config"]))
    except (KeyError, json.JSONDecodeError, TypeError) as e:
        raise FileFormatError(f"{file}: metadata 'config' is missing or not JSON ({e})") from None
    check_params(params, config, str(file))
    manifest = {}
    if (folder / "manifest.json").is_file():
        try:
            manifest = json.loads((folder / "manifest.json").read_text())
        except json.JSONDecodeError as e:
            raise FileFormatError(f"{folder / 'manifest.json'}: not valid JSON ({e})") from None
    return params, config, manifest


def load_value(folder) -> dict[str, np.ndarray] | None:
    from safetensors.numpy import load_file

    file = Path(folder) / "value.safetensors"
    return load_file(str(file)) if file.is_file() else None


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
