"""Time one generation of a discovery search: the whole population trained and evaluated, through the
code ``mpo discover`` runs (``bench_mujoco.discover.prepare`` and ``make_fitness``).

The default is the thesis's scale (issue: at most 60 s per generation on one H100): the recipe
``tla_1s_learned_noisy03.yaml`` (256 members, TLA, 1280 rows, 12 epochs, 126-unit learned g, psi and
phi^-1) with 100 episodes per member on ``engine: mjx``. Two generations run: the first includes
compilation, the second is the steady state a search pays per generation. Prints one JSON line with
both times, agents trained per minute and the device.

    python benchmarks/discover_generation.py                                  # paper scale (GPU)
    python benchmarks/discover_generation.py strategy.population=8 dataset.rows=64 fitness.episodes=4  # CPU check

Arguments are recipe overrides (``key.sub=value``); ``--recipe`` picks another discovery recipe. The
datasets go to the recipe's cache (generated on first use: about a minute at 1280 rows on 16 cores).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default=str(ROOT / "recipes" / "discover" / "tla_1s_learned_noisy03.yaml"))
    ap.add_argument("--generations", type=int, default=2, help="generations to time (the first compiles)")
    ap.add_argument("overrides", nargs="*", help="recipe overrides (default engine: fitness.engine=mjx)")
    args = ap.parse_args(argv)

    from bench_mujoco.xla_cpu import pin_xla_cpu

    pin_xla_cpu()
    import jax

    from bench_mujoco import discover
    from mpo import es

    overrides = ["fitness.engine=mjx", "comparison=null", *args.overrides]
    r = discover.resolved(discover.load_recipe(args.recipe, overrides), args.recipe)
    t0 = time.perf_counter()
    p = discover.prepare(r, args.recipe)
    prepare_s = time.perf_counter() - t0
    spec = r.strategy
    strategy, params = es.make_strategy(spec, p.space.x0)
    key = jax.random.key(r.seed)
    state = strategy.init(key, jax.numpy.asarray(p.space.x0, jax.numpy.float32), params)
    with tempfile.TemporaryDirectory() as tmp:
        fitness = discover.make_fitness(r, p.space, p.data, p.config, p.start, p.task, Path(tmp) / "members")
        times, fits = [], []
        for g in range(args.generations):
            key, k_ask, k_eval = jax.random.split(key, 3)
            population, state = strategy.ask(k_ask, state, params)
            t0 = time.perf_counter()
            fit = fitness(population, es.member_keys(k_eval, spec), g)
            times.append(round(time.perf_counter() - t0, 2))
            fits.append(float(sum(f for f in fit if f == f) / max(1, sum(f == f for f in fit))))
            members = json.loads((Path(tmp) / "members" / f"gen_{g:04d}.json").read_text())
            print(f"generation {g}: {times[-1]:.1f} s (train {members['train_s']:.1f} s, evaluation "
                  f"{members['eval_s']:.1f} s), mean fitness {fits[-1]:.1f}", file=sys.stderr)
    steady = times[-1]
    print(json.dumps({
        "recipe": args.recipe, "overrides": overrides, "population": spec.population, "rows": r.dataset.rows,
        "epochs": r.training.epochs, "episodes": r.fitness.episodes, "engine": r.fitness.engine,
        "space": p.space.describe(), "prepare_s": round(prepare_s, 1), "generation_s": times,
        "steady_generation_s": steady, "agents_per_minute": round(spec.population / (steady / 60.0), 1),
        "device": str(jax.devices()[0]), "backend": jax.default_backend(), "devices": jax.device_count(),
        "host": platform.node(), "goal_s": 60.0,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
