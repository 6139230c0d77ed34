"""Shared helpers: random preference batches in float64 and conversion to each framework, and the
scripts of benchmarks/ loaded by path."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import mpo

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def pytest_configure(config):
    """Pin XLA:CPU's instruction set and threads before any test starts JAX, as every `mpo` command does
    (``bench_mujoco.xla_cpu.pin_xla_cpu``): runs inside the test process then compute what the commands
    a test starts as subprocesses compute, on AVX-512 hosts too (unpinned, they differ in the last bits,
    and a search amplifies that)."""
    try:
        from bench_mujoco.xla_cpu import pin_xla_cpu
    except ImportError:
        return
    pin_xla_cpu()


def benchmark_script(name: str):
    """A script of benchmarks/ (``benchmarks/<name>.py``, not a package module) loaded by path."""
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def random_batch(seed=0, size=16, low=-40.0, high=-0.05, progress=0.37):
    rng = np.random.default_rng(seed)
    lw, ll, rw, rl = (rng.uniform(low, high, size) for _ in range(4))
    nw, nl = (rng.integers(1, 40, size).astype(np.float64) for _ in range(2))
    return mpo.PairBatch(lw, ll, rw, rl, nw, nl, progress)


def to_torch(batch, requires_grad=True, dtype=None):
    import torch

    dtype = dtype or torch.float64

    def conv(x, grad):
        if x is None or isinstance(x, float):
            return x
        return torch.tensor(np.asarray(x), dtype=dtype, requires_grad=grad)

    return mpo.PairBatch(*(conv(x, requires_grad and i < 2) for i, x in enumerate(batch)))


def to_jax(batch, dtype=None):
    import jax.numpy as jnp

    dtype = dtype or jnp.float64
    return mpo.PairBatch(*(x if x is None or isinstance(x, float) else jnp.asarray(x, dtype=dtype) for x in batch))


@pytest.fixture
def jax_x64():
    """JAX with 64-bit types for this test only (a global switch would change other tests' JAX)."""
    jax = pytest.importorskip("jax")
    with jax.enable_x64(True):
        yield jax


# Hyper-parameters that make each objective's terms matter (not the defaults only).
SAMPLE_HP = {
    "sft": {}, "dpo": {"beta": 0.3}, "ipo": {"tau": 0.2}, "cpo": {"beta": 0.4, "alpha": 0.7},
    "orpo": {"lam": 0.8}, "rdpo": {"beta": 0.2, "alpha": 0.05}, "simpo": {"beta": 2.5, "gamma": 0.4},
    "rrhf": {"lam": 0.6}, "slic": {"lam": 0.3, "delta": 2.0}, "lpo": {"lam": 1.5}, "kto": {"beta": 0.2},
    "fdpo": {"beta": 0.3}, "mpo_2s": {"beta": 0.2, "phi_inv": {"name": "tsallis", "q": 1.5}},
    "mpo_1s": {"lam": 0.5, "phi_inv": "sinh"}, "ta_mpo": {"beta": 0.5, "gamma": 0.2, "schedule": "sigmoid"},
}


@pytest.fixture(scope="module")
def jax_compilation_cache(tmp_path_factory):
    """JAX's persistent compilation cache in a temporary folder for one test module, then as it was:
    modules that compile the same programs many times (the bench's training stages) reuse them.
    Use with ``pytestmark = pytest.mark.usefixtures("jax_compilation_cache")``."""
    import jax
    from jax._src import compilation_cache

    keys = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
            "jax_persistent_cache_min_entry_size_bytes")
    old = {k: getattr(jax.config, k) for k in keys}
    compilation_cache.reset_cache()
    jax.config.update("jax_compilation_cache_dir", str(tmp_path_factory.mktemp("jax_cache")))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    yield
    for k, v in old.items():
        jax.config.update(k, v)
    compilation_cache.reset_cache()
