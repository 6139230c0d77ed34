"""XLA:CPU pinned to settings that give the same numbers on every host: an instruction set, no YNNPACK
fusions, a thread-pool size. Called by the command entry points (``mpo bench``, ``mpo discover``, the
benchmarks, the test session) before anything starts JAX; library functions only read what is in
effect (``xla_cpu_in_effect``), so importing or calling the bench never edits ``os.environ``.

Why: XLA:CPU compiles for the host's instruction set (AVX-512 hosts differ from AVX2 ones in the last
bits), hands some reductions to YNNPACK kernels chosen at run time from the CPU's features, and splits
sums over its thread pool (1, 2 and 4 threads give three sets of weights); evaluation's chaotic
rollouts grow such bits into different returns (docs/bench.md, "Reproducibility")."""

from __future__ import annotations

import logging
import os
import platform

log = logging.getLogger("bench_mujoco.xla_cpu")

XLA_CPU_ISA = "AVX2"  # what XLA:CPU compiles for on x86-64 (AVX-512 hosts would otherwise differ)
XLA_CPU_THREADS = 2  # XLA:CPU's thread-pool size: its sums depend on it (1, 2 and 4 give three results)
# XLA:CPU hands some reductions to YNNPACK (the log-density's sum over action dimensions), whose
# kernels are chosen at run time from the CPU's features, past xla_cpu_max_isa: XLA's own code for them
XLA_CPU_NO_YNN = "--xla_cpu_experimental_ynn_fusion_type=-dot,-eltwise,-reduce"


def _host_has(feature: str) -> bool:
    try:
        from numpy._core._multiarray_umath import __cpu_features__

        return bool(__cpu_features__.get(feature, False))
    except ImportError:  # numpy < 2
        try:
            return feature.lower() in open("/proc/cpuinfo").read()
        except OSError:
            return False


def pin_xla_cpu(isa: str = XLA_CPU_ISA, threads: int = XLA_CPU_THREADS) -> dict:
    """Make XLA:CPU's numbers independent of the host, where the user has not chosen otherwise.

    Before JAX's CPU backend starts (it reads both variables then): append ``--xla_cpu_max_isa=<isa>``
    to ``XLA_FLAGS`` on an x86-64 host that has ``isa``, unless ``XLA_FLAGS`` names a
    ``xla_cpu_max_isa`` already; append ``XLA_CPU_NO_YNN`` (XLA's own code instead of YNNPACK's
    run-time-dispatched kernels) unless it names a YNN fusion setting; set ``PJRT_NPROC=<threads>``
    unless ``PJRT_NPROC`` or ``NPROC`` is
    set. Once the backend has started nothing can change, and this only reports. Returns what is in
    effect (``metrics.json`` of every cell records it). Set ``PJRT_NPROC`` yourself to use more cores,
    at the price of results that match only runs with the same thread count."""
    global _PINNED
    from jax._src import xla_bridge

    if _PINNED is not None:  # pinned by an earlier call, before the backend started
        return dict(_PINNED)
    started = xla_bridge.backends_are_initialized()
    if not started:
        flags = os.environ.get("XLA_FLAGS", "")
        if ("xla_cpu_max_isa" not in flags and platform.machine().lower() in ("x86_64", "amd64")
                and _host_has(isa)):
            os.environ["XLA_FLAGS"] = flags = f"{flags} --xla_cpu_max_isa={isa}".strip()
        if "ynn_fusion_type" not in flags:
            os.environ["XLA_FLAGS"] = f"{flags} {XLA_CPU_NO_YNN}".strip()
        if "PJRT_NPROC" not in os.environ and "NPROC" not in os.environ:
            os.environ["PJRT_NPROC"] = str(int(threads))
    out = {**_settings(), "set_before_backend_start": not started}
    if started:
        log.debug("JAX's backend started before pin_xla_cpu: XLA:CPU may run with the host's ISA and threads (%s)", out)
    else:
        _PINNED = out
    return dict(out)


_PINNED: dict | None = None


def _settings() -> dict:
    flags = os.environ.get("XLA_FLAGS", "").split()

    def value(name):  # the value of --name=... in XLA_FLAGS, or None
        return next((f.split("=", 1)[1] for f in flags if f.startswith(f"--{name}=")), None)

    return {"max_isa": value("xla_cpu_max_isa"), "ynn_fusion_type": value("xla_cpu_experimental_ynn_fusion_type"),
            "threads": os.environ.get("PJRT_NPROC", os.environ.get("NPROC"))}


def xla_cpu_in_effect() -> dict:
    """What XLA:CPU runs with, without changing it: the pinned settings if ``pin_xla_cpu`` ran before the
    backend started, else the environment's (``set_before_backend_start`` false: unpinned)."""
    if _PINNED is not None:
        return dict(_PINNED)
    return {**_settings(), "set_before_backend_start": False}
