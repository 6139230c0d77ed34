"""Reproducibility across machines (docs/bench.md, "Reproducibility"): what differs between two x86-64
machines of the same kind is emulated on one, by the environment variables that change which kernels
OpenBLAS and numpy pick (OPENBLAS_CORETYPE, NPY_DISABLE_CPU_FEATURES), by the simulation's thread
count and by XLA's thread-pool size (a process confined to one CPU)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench_mujoco import exact_math as exm, numpy_policies as npol, policy as pol

ROOT = Path(__file__).resolve().parents[1]
X86_AVX = platform.machine().lower() in ("x86_64", "amd64") and "avx" in (
    Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else "")
# each of these changes the last bits of numpy's tanh or OpenBLAS's matrix product on an x86-64 CPU
MACHINE_LIKE = [{"OPENBLAS_CORETYPE": "Sandybridge"}, {"NPY_DISABLE_CPU_FEATURES": "AVX512F,AVX512_SKX,AVX2,FMA3"},
                {"OPENBLAS_CORETYPE": "Prescott", "OPENBLAS_NUM_THREADS": "1"}]


def _run(code: str, env: dict | None = None, cpus: int | None = None) -> str:
    full = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    for k in ("PJRT_NPROC", "NPROC", "XLA_FLAGS"):
        full.pop(k, None)  # as a fresh shell would have them
    if cpus is not None:  # confine the child (and so XLA's default thread pool) to `cpus` CPUs
        code = f"import os; os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:{cpus}])\n" + code
    out = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip().splitlines()[-1]


# -- the reproducible forward pass: accuracy and the same bits in every configuration ------------------


def test_reproducible_functions_match_numpy():
    x = np.concatenate([np.linspace(-60, 60, 100001), np.logspace(-300, 2, 500), -np.logspace(-300, 2, 500), [0.0]])
    np.testing.assert_allclose(exm.tanh_reproducible(x), np.tanh(x), rtol=0, atol=4e-16)
    np.testing.assert_allclose(exm.softplus_reproducible(x), np.logaddexp(x, 0.0), rtol=2e-15, atol=0)
    np.testing.assert_allclose(exm.exp_reproducible(x), np.exp(x), rtol=2e-15, atol=0)
    y = np.concatenate([np.logspace(-300, 0, 2000), [0.0]])
    np.testing.assert_allclose(exm.log1p_reproducible(y), np.log1p(y), rtol=2e-15, atol=0)
    assert exm.exp_reproducible(np.array([-1e4]))[0] == 0.0 and np.isfinite(exm.exp_reproducible(np.array([1e4])))[0]
    assert np.signbit(exm.tanh_reproducible(np.array([-0.0]))[0])


def test_forward_reproducible_is_the_network():
    config = pol.PolicyConfig(obs_size=27, action_size=8)
    params = {k: v.astype(np.float64) for k, v in pol.init_params(config, seed=2).items()}
    rng = np.random.default_rng(0)
    obs, noise = 3 * rng.standard_normal((300, 27)), rng.standard_normal((300, 8))
    for nz in (None, noise):
        a, raw = exm.forward_reproducible(params, obs, config, nz)
        a_ref, raw_ref = pol.act(np, params, obs, config, nz)
        np.testing.assert_allclose(raw, raw_ref, rtol=0, atol=1e-13)
        np.testing.assert_allclose(a, a_ref, rtol=0, atol=1e-13)


def test_stacked_policy_gives_each_agent_its_own_bits():
    config = pol.PolicyConfig(obs_size=11, action_size=3)
    agents = [pol.init_params(config, seed=s) for s in range(3)]
    stacked = npol.StackedPolicy({k: np.stack([a[k] for a in agents]) for k in agents[0]}, config,
                                np.array([0, 1, 2, 1, 0]), deterministic=True)
    obs = np.random.default_rng(0).standard_normal((5, 11))
    a, raw = stacked(obs, None, np.arange(5))
    for i, k in enumerate([0, 1, 2, 1, 0]):
        ai, ri = npol.NumpyPolicy(agents[k], config, deterministic=True)(obs[i:i + 1])
        np.testing.assert_array_equal(a[i], ai[0])
        np.testing.assert_array_equal(raw[i], ri[0])
    a_sub, _ = stacked(obs[[3, 4]], None, np.array([3, 4]))  # a smaller live set: the cache follows it
    np.testing.assert_array_equal(a_sub, a[[3, 4]])


def test_numpy_policy_noise_of_an_env_does_not_depend_on_the_others():
    config = pol.PolicyConfig(obs_size=11, action_size=3)
    policy = npol.NumpyPolicy(pol.init_params(config, seed=1), config, n_envs=4)
    assert policy.indexed
    obs = np.zeros((4, 11))
    _, raw_all = policy(obs, np.random.default_rng(5), np.arange(4))
    _, raw_one = policy(obs[[2]], np.random.default_rng(5), np.array([2]))
    np.testing.assert_array_equal(raw_one[0], raw_all[2])


_FORWARD = """
import hashlib, numpy as np
from bench_mujoco import policy as pol, numpy_policies as npol
config = pol.PolicyConfig(obs_size=27, action_size=8)
p = {k: 2.0 * v.astype(np.float64) for k, v in pol.init_params(config, seed=4).items()}
rng = np.random.default_rng(1)
obs, noise = 3 * rng.standard_normal((2000, 27)), rng.standard_normal((2000, 8))
new = np.concatenate(npol.NumpyPolicy(p, config)(obs, np.random.default_rng(2)), -1)  # what datasets run
old = np.concatenate(pol.act(np, p, obs, config, noise), -1)  # BLAS and numpy's SIMD tanh
print(hashlib.sha256(new.tobytes()).hexdigest(), hashlib.sha256(old.tobytes()).hexdigest())
"""


@pytest.mark.skipif(not X86_AVX, reason="emulates x86-64 kernel choices (OpenBLAS core types, numpy SIMD loops)")
def test_policy_forward_is_the_same_under_other_cpu_kernels():
    base_new, base_old = _run(_FORWARD).split()
    olds = []
    for env in MACHINE_LIKE:
        new, old = _run(_FORWARD, env).split()
        assert new == base_new, f"forward_reproducible changed under {env}"
        olds.append(old)
    # the control: the BLAS + numpy-SIMD forward pass (before the fix) does change, so this test can fail
    assert any(o != base_old for o in olds)


# -- datasets and evaluation: the same bytes whatever the threads and kernels ------------------------------

_POOL = """
import hashlib, json, numpy as np
from bench_mujoco import dataset as ds
from bench_mujoco.recipe import EXPERTS_DIR
good, bad = ds.load_agent(EXPERTS_DIR / "tla_target"), ds.load_agent(EXPERTS_DIR / "ant_original")
out = ds.generate_pool("tla", good[:2], bad[:2], "base", 4, 120, 0, nthread=NTHREAD, show_progress=False)
print(json.dumps({k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest() for k, v in sorted(out.items())}))
"""


@pytest.mark.slow
@pytest.mark.skipif(not X86_AVX, reason="emulates x86-64 kernel choices")
def test_dataset_bytes_do_not_depend_on_threads_or_cpu_kernels():
    ref = json.loads(_run(_POOL.replace("NTHREAD", "2")))
    assert json.loads(_run(_POOL.replace("NTHREAD", "1"), MACHINE_LIKE[0])) == ref
    assert json.loads(_run(_POOL.replace("NTHREAD", "3"), MACHINE_LIKE[1])) == ref


def test_pool_cache_key_names_the_generator_and_versions():
    import mujoco

    from bench_mujoco.dataset import PoolSpec, _versions

    v = _versions()
    assert mujoco.__version__ in v and np.__version__ in v
    a = PoolSpec({"name": "tla"}, "g", "b", "base", 8, 10, 0, v)
    assert a.key() != PoolSpec({"name": "tla"}, "g", "b", "base", 8, 10, 0, "").key()  # pools of older code
    assert a.key() != PoolSpec({"name": "tla"}, "g", "b", "base", 8, 10, 0, v + "x").key()


def test_judge_probability_is_reproducible():
    from bench_mujoco.dataset import bradley_terry

    r = np.array([[10.0, 3.0], [1.0, 1.0], [0.0, 50.0]])
    _, p = bradley_terry(r, 10.0, np.random.default_rng(0))
    np.testing.assert_allclose(p, 1.0 / (1.0 + np.exp(-(r[:, 0] - r[:, 1]) / 10.0)), rtol=0, atol=2e-16)
    assert p[1] == 0.5


# -- training: XLA:CPU pinned to one ISA and one thread-pool size ---------------------------------------------

_TRAIN = """
import hashlib, json, numpy as np
from bench_mujoco.xla_cpu import pin_xla_cpu
pin_xla_cpu()  # as every command does before JAX starts
import mpo
from bench_mujoco import offline
from bench_mujoco.policy import PolicyConfig, init_params
config = PolicyConfig(obs_size=27, action_size=8)
rng = np.random.default_rng(0)
N, T = 8, 1000  # smaller problems (T = 500) happen to give the same sums on 1 and 2 threads
data = {"obs_c": rng.standard_normal((N, T, 27)).astype(np.float32), "raw_c": rng.standard_normal((N, T, 8)).astype(np.float32),
        "obs_r": rng.standard_normal((N, T, 27)).astype(np.float32), "raw_r": rng.standard_normal((N, T, 8)).astype(np.float32),
        "len_c": np.full(N, T, np.int32), "len_r": np.full(N, T, np.int32)}
init = offline.initial_params(config, 2, init_params(config, seed=1), 0)
params, metrics = offline.train_agents(data, [offline.Stage(mpo.objective("sft"), 2)], config, init, seed=0)
h = hashlib.sha256(b"".join(np.ascontiguousarray(params[k]).tobytes() for k in sorted(params))).hexdigest()
print(json.dumps({"sha": h, "xla_cpu": metrics["xla_cpu"]}))
"""


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs two CPUs to compare with a process confined to one")
def test_trained_weights_do_not_depend_on_the_cpus_the_process_sees():
    """XLA:CPU splits some sums over its thread pool, whose size follows the CPUs a process may use
    (measured: 1, 2 and 4 threads give three different sets of weights). pin_xla_cpu fixes it at 2."""
    pytest.importorskip("jax")
    wide = json.loads(_run(_TRAIN))
    narrow = json.loads(_run(_TRAIN, cpus=1))
    assert wide["xla_cpu"]["threads"] == "2" and wide["xla_cpu"]["set_before_backend_start"]
    if X86_AVX and "avx2" in Path("/proc/cpuinfo").read_text():
        assert wide["xla_cpu"]["max_isa"] == "AVX2"
    assert wide["xla_cpu"]["ynn_fusion_type"] == "-dot,-eltwise,-reduce"
    assert narrow["sha"] == wide["sha"]


def test_training_program_has_no_run_time_dispatched_library_kernels():
    """Under the pin (conftest pins the test process as every command does), the epoch program is
    XLA's own code, capped at XLA_CPU_ISA: no YNNPACK fusion, whose kernels follow the CPU's features
    at run time (unpinned, the log-density's sum over action dimensions went to YNNPACK, and the
    trained weights changed with it)."""
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    import mpo
    from bench_mujoco import offline
    from bench_mujoco.policy import PolicyConfig, init_params

    config = PolicyConfig(obs_size=27, action_size=8)  # the Ant's sizes: YNNPACK takes the sum at this scale
    rng = np.random.default_rng(0)
    data = {f"{k}_{s}": jnp.asarray(rng.standard_normal((4, 1000, d)), jnp.float32)
            for k, d in (("obs", 27), ("raw", 8)) for s in "cr"}
    data.update(len_c=jnp.full(4, 1000, jnp.int32), len_r=jnp.full(4, 900, jnp.int32))
    train, fixed = offline.split_params({k: jnp.asarray(v) for k, v in
                                         offline.initial_params(config, 2, init_params(config, seed=1), 0).items()})
    program = offline.make_epoch_program(offline.ProgramSpec.of(mpo.objective("cpo"), config,
                                                                offline.OptimizerSettings(), 4, False))
    state = program.init(train, fixed, jax.random.split(jax.random.PRNGKey(0), 2))
    args = offline.EpochArgs(0, 2, 0, offline.OptimizerSettings().learning_rate)
    text = program.epoch.lower(state, offline.StageInputs(), data, args).compile().as_text()
    assert "__ynn_fusion" not in text and "xnn" not in text.lower()


def test_pin_xla_cpu_respects_the_users_choice():
    pytest.importorskip("jax")
    code = ("import json; from bench_mujoco.xla_cpu import pin_xla_cpu; "
            "print(json.dumps(pin_xla_cpu()))")
    mine = json.loads(_run("import os; os.environ['PJRT_NPROC'] = '7'; "
                           "os.environ['XLA_FLAGS'] = '--xla_cpu_max_isa=SSE4_2 "
                           "--xla_cpu_experimental_ynn_fusion_type=reduce'\n" + code))
    assert mine["threads"] == "7" and mine["max_isa"] == "SSE4_2" and mine["ynn_fusion_type"] == "reduce"


def test_library_calls_leave_the_environment_alone():
    """Training agents through the library edits no environment variable (the commands pin XLA:CPU,
    bench_mujoco.xla_cpu); it records what was in effect."""
    code = ("import json, os; before = dict(os.environ)\n"
            "import numpy as np\n"
            "from bench_mujoco import offline\n"
            "from bench_mujoco.policy import PolicyConfig, init_params\n"
            "import mpo\n"
            "config = PolicyConfig(obs_size=3, action_size=2, hidden=(4,))\n"
            "rng = np.random.default_rng(0)\n"
            "data = {f'{k}_{s}': rng.standard_normal((4, 5, d)).astype(np.float32) for k, d in (('obs', 3), ('raw', 2)) for s in 'cr'}\n"
            "data.update(len_c=np.full(4, 5, np.int32), len_r=np.full(4, 5, np.int32))\n"
            "_, m = offline.train_agents(data, [offline.Stage(mpo.objective('cpo'), 1)], config,\n"
            "                            offline.initial_params(config, 1, init_params(config), 0))\n"
            "print(json.dumps({'same': dict(os.environ) == before, 'xla_cpu': m['xla_cpu']}))")
    out = json.loads(_run(code))  # a fresh shell's environment: no XLA_FLAGS, PJRT_NPROC or NPROC
    assert out["same"] and out["xla_cpu"]["set_before_backend_start"] is False
