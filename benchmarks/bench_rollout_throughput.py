"""Native evaluation throughput with the policy in the loop, as a ratio of raw ``mujoco.rollout`` stepping.

Measured side by side in one run, same task model, batch, threads and horizon:

  raw        ``Rollout.rollout`` alone, open loop, replaying the very controls the policy run chose (so the
             physics, contacts included, is the same work), in the faster of two forms: one call over the
             whole horizon (raw-1call) or one call per env step carrying only the state (raw-percall).
             The ratios use the faster one: the ceiling
  stepped    the bench's engine (``NativeEngine.step``) called once per env step with those controls:
             observation, reward, termination and state bookkeeping, no policy
  policy     the same with a brax-PPO-shaped policy (obs normaliser, MLP (32,)x4 swish, tanh-normal
             sampling) evaluated in numpy between env steps: what evaluation and dataset generation run
  policy-jax the same with the policy jit-compiled in JAX (optional, --jax)

Prints env steps per second and each as a ratio of raw. Goal (issue 3): policy / raw >= 0.7.

    python benchmarks/bench_rollout_throughput.py [--task ant] [--batch 128] [--steps 200] [--nthread 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def best_of(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="ant")
    ap.add_argument("--batch", type=int, default=128, help="environments stepped together")
    ap.add_argument("--steps", type=int, default=200, help="env steps per measurement")
    ap.add_argument("--nthread", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeats", type=int, default=3, help="best of this many measurements")
    ap.add_argument("--jax", action="store_true", help="also time the policy evaluated by jax.jit")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)

    import mujoco
    from mujoco import rollout

    from bench_mujoco.native import NativeEngine
    from bench_mujoco.numpy_policies import NumpyPolicy
    from bench_mujoco.policy import PolicyConfig, init_params
    from bench_mujoco.tasks import get_task

    task = get_task(args.task)
    n, T = args.batch, args.steps
    rng = np.random.default_rng(0)
    eng = NativeEngine(task, nthread=args.nthread)
    start = eng.reset(rng, n)
    recorded = np.zeros((n, T, task.action_size))  # filled by the policy run, replayed by raw and stepped

    # raw: one call, whole horizon, open loop
    model = eng.model
    datas = [mujoco.MjData(model) for _ in range(max(1, args.nthread))]
    nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
    init = np.zeros((n, nstate))
    init[:, 1:1 + model.nq], init[:, 1 + model.nq:1 + model.nq + model.nv] = start.qpos, start.qvel
    ctrl = np.empty((n, T * task.frame_skip, task.action_size))
    out = np.empty((n, T * task.frame_skip, nstate))
    sens = np.empty((n, T * task.frame_skip, 0))
    pool = rollout.Rollout(nthread=args.nthread if args.nthread > 1 else 0)

    def raw():
        pool.rollout([model] * n, datas, init, ctrl, skip_checks=True, nstep=T * task.frame_skip,
                     initial_warmstart=None, state=out, sensordata=sens, chunk_size=eng.chunk_size(n))

    init1 = init.copy()
    out1 = np.empty((n, task.frame_skip, nstate))
    sens1 = np.empty((n, task.frame_skip, 0))
    ctrl1 = np.empty((T, n, task.frame_skip, task.action_size))

    def raw_percall():
        init1[:] = init
        for t in range(T):
            pool.rollout([model] * n, datas, init1, ctrl1[t], skip_checks=True, nstep=task.frame_skip,
                         initial_warmstart=None, state=out1, sensordata=sens1, chunk_size=eng.chunk_size(n))
            init1[:] = out1[:, -1]

    def stepped():
        s = start
        for t in range(T):
            s, obs, terms = eng.step(s, recorded[:, t])

    config = PolicyConfig(obs_size=task.obs_size, action_size=task.action_size)
    params = init_params(config, seed=0)
    params["normalizer/std"] = np.full(task.obs_size, 2.0, np.float32)
    np_policy = NumpyPolicy(params, config, deterministic=False)

    def with_policy(policy):
        def run():
            prng = np.random.default_rng(1)
            s = start
            obs = eng.observe(s)
            for t in range(T):
                a, _ = policy(obs, prng)
                s, obs, terms = eng.step(s, a)
                recorded[:, t] = a
        return run

    with_policy(np_policy)()  # records the controls; warms up thread pool, buffers, caches
    ctrl[:] = np.repeat(recorded, task.frame_skip, axis=1)
    for t in range(T):
        ctrl1[t] = recorded[:, t, None, :]
    raw(), raw_percall(), stepped()
    rows = {"raw-1call": [], "raw-percall": [], "stepped": [], "policy": []}
    for _ in range(args.repeats):  # interleaved, so that load on a shared machine hits all alike
        rows["raw-1call"].append(best_of(raw, 1))
        rows["raw-percall"].append(best_of(raw_percall, 1))
        rows["stepped"].append(best_of(stepped, 1))
        rows["policy"].append(best_of(with_policy(np_policy), 1))
    rows = {k: min(v) for k, v in rows.items()}
    rows = {"raw": min(rows["raw-1call"], rows["raw-percall"]), **rows}
    if args.jax:
        import jax
        import jax.numpy as jnp

        from bench_mujoco.evaluate import jax_policy

        f = jax.jit(jax_policy(params, config, deterministic=False))
        key = [jax.random.PRNGKey(0)]

        def jpolicy(obs, prng):
            key[0], k = jax.random.split(key[0])
            return np.asarray(f(jnp.asarray(obs, jnp.float32), k), dtype=np.float64), None

        with_policy(jpolicy)()
        rows["policy-jax"] = best_of(with_policy(jpolicy), args.repeats)
    eng.close()
    pool.close()

    steps = n * T
    print(f"task {task.name}, batch {n}, {T} env steps ({task.frame_skip} physics steps each), "
          f"{args.nthread} threads, best of {args.repeats}")
    print(f"{'':<12}{'env steps/s':>14}{'ratio to raw':>14}")
    figures = {}
    for k, sec in rows.items():
        figures[k] = {"env_steps_per_s": steps / sec, "ratio_to_raw": rows["raw"] / sec}
        print(f"{k:<12}{steps / sec:>14,.0f}{rows['raw'] / sec:>14.3f}")
    ratio = rows["raw"] / rows["policy"]
    print(f"policy-in-the-loop / raw rollout = {ratio:.3f} (goal >= 0.7: {'met' if ratio >= 0.7 else 'NOT met'})")
    if args.json:
        from mpo.provenance import run_info
        from mpo.run_folder import write_json_atomic

        write_json_atomic(args.json, run_info(benchmark="rollout_throughput", task=task.name, batch=n, steps=T,
                                              nthread=args.nthread, figures=figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
