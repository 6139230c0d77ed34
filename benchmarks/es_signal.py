"""How far does a search's strategy follow a gradient it sees at a given signal-to-noise ratio? A
simulated scaling study over members and generations, with the strategy a discovery recipe runs.

The fitness is a plane plus noise, F(x) = b <u, x - x0> + n with u a random unit direction and n an
independent standard normal draw per member, b set so that an antithetic pair's difference at the
recipe's starting sigma has the signal-to-noise ratio ``s`` (signal variance 4 b^2 sigma^2 against the
noise's 2: b = sqrt(s / 2) / sigma). That is the optimistic case: the slope measured at the start
persists everywhere (whether it does on the bench is not measured; docs/discovery.md). The recipe's
strategy (``mpo.es.search``: Open-ES, centred ranks, Adam, sigma's decay) runs ``G`` generations of
``P`` members in the recipe's dimension, and what is read is the cosine between the answer's
displacement and u: 1 follows the gradient, about 0 (sd 1/sqrt(d)) is the pure-noise search of
``benchmarks/null_search.py``. Printed beside it: the estimate docs/discovery.md uses,
cos^2 = N G s / (N G s + d (1 + s)) with N = P / 2 pairs, and what the run would cost in agents.

    python benchmarks/es_signal.py --recipe recipes/discover/tla_1s_learned_noisy03_cpu.yaml \\
        --snr 0 0.1 0.3 --population 16 64 256 --generations 20 80 256 --seeds 4 --out runs/null/es_signal.json

Each search takes about a second to a few (no agent is trained).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def predicted_cosine(pairs: int, generations: int, snr: float, dim: int) -> float:
    """sqrt(N G s / (N G s + d (1 + s))): the accumulated estimate's expected cosine with the gradient."""
    signal = pairs * generations * snr
    return float(np.sqrt(signal / (signal + dim * (1.0 + snr))))


def plane_fitness(direction: np.ndarray, x0: np.ndarray, snr: float, sigma: float, rng):
    """F(x) = b <u, x - x0> + N(0, 1) per member, b giving a pair at ``sigma`` the ratio ``snr``."""
    b = np.sqrt(snr / 2.0) / sigma

    def fitness(population, keys, g):
        x = np.asarray(population, np.float64)
        return b * (x - x0) @ direction + rng.standard_normal(x.shape[0])

    return fitness


def followed(strategy, dim: int, snr: float, generations: int, seed: int) -> float:
    """The cosine between the answer's displacement and the plane's gradient, for one search."""
    from mpo import es

    rng = np.random.default_rng([seed, 0x51C])
    u = rng.standard_normal(dim)
    u /= np.linalg.norm(u)
    x0 = np.zeros(dim)
    result = es.search(plane_fitness(u, x0, snr, strategy.sigma, rng), x0, strategy, generations, seed=seed,
                       show_progress=False)
    move = np.asarray(result.mean, np.float64) - x0
    return float(move @ u / max(np.linalg.norm(move), 1e-300))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--recipe", required=True, help="the mpo discover recipe whose strategy and dimension are simulated")
    ap.add_argument("--snr", type=float, nargs="+", default=[0.0, 0.1, 0.3], help="a pair's signal-to-noise ratio at the start")
    ap.add_argument("--population", type=int, nargs="+", default=None, help="members (default: the recipe's)")
    ap.add_argument("--generations", type=int, nargs="+", default=None, help="generations (default: the recipe's)")
    ap.add_argument("--seeds", type=int, default=4, help="searches per cell")
    ap.add_argument("--dim", type=int, default=None, help="the dimension (default: the recipe's space, read from its data)")
    ap.add_argument("--out", help="a JSON file for every cell")
    args, overrides = ap.parse_known_args(argv)
    bad = ([f"--snr {x:g} (a ratio of variances, >= 0)" for x in args.snr if not x >= 0]
           + [f"--population {p} (an even number >= 2: antithetic pairs)" for p in args.population or [] if p < 2 or p % 2]
           + [f"--generations {g} (>= 1)" for g in args.generations or [] if g < 1]
           + ([f"--seeds {args.seeds} (>= 1)"] if args.seeds < 1 else [])
           + ([f"--dim {args.dim} (>= 1)"] if args.dim is not None and args.dim < 1 else []))
    if bad:
        ap.error("; ".join(bad))

    from tqdm import tqdm

    from bench_mujoco.discover import load_recipe, prepare
    from bench_mujoco.discover_recipe import resolved
    from bench_mujoco.xla_cpu import pin_xla_cpu
    from mpo.errors import MPOError
    from mpo.provenance import git_commit, machine, versions

    pin_xla_cpu()
    try:
        r = resolved(load_recipe(args.recipe, overrides), args.recipe)
        dim = args.dim or prepare(r, args.recipe).space.dim
    except MPOError as e:
        print(e, file=sys.stderr)
        return 2
    if r.strategy.name != "open_es":
        print(f"{args.recipe}: strategy.name is {r.strategy.name!r}; this simulation reads Open-ES's antithetic pairs",
              file=sys.stderr)
        return 2
    pops, gens = args.population or [r.strategy.population], args.generations or [r.generations]
    cells = list(itertools.product(args.snr, pops, gens))
    rows, t0 = [], time.time()
    bar = tqdm(total=len(cells) * args.seeds, unit="search", desc="simulated searches")
    for snr, pop, gen in cells:
        strategy = dataclasses.replace(r.strategy, population=pop)
        cos = []
        for seed in range(args.seeds):
            cos.append(followed(strategy, dim, snr, gen, seed))
            bar.update(1)
        rows.append({"snr": snr, "population": pop, "generations": gen, "agents": pop * gen,
                     "cosine_mean": float(np.mean(cos)), "cosine_sd": float(np.std(cos, ddof=1)) if len(cos) > 1 else None,
                     "cosines": cos, "predicted": predicted_cosine(pop // 2, gen, snr, dim)})
    bar.close()
    print(f"{args.recipe}: dimension {dim}, sigma {r.strategy.sigma}, decay {r.strategy.sigma_decay}, "
          f"Adam {r.strategy.learning_rate}, {r.strategy.shaping}; {args.seeds} searches a cell")
    print("| SNR of a pair | members | generations | agents | cosine with the gradient: mean ± sd | estimate |")
    print("| --- | --- | --- | --- | --- | --- |")
    for c in rows:
        sd = f" ± {c['cosine_sd']:.2f}" if c["cosine_sd"] is not None else ""
        print(f"| {c['snr']:g} | {c['population']} | {c['generations']} | {c['agents']} | {c['cosine_mean']:.2f}{sd} | "
              f"{c['predicted']:.2f} |")
    result = {"recipe": args.recipe, "overrides": overrides, "dim": dim, "seeds": args.seeds, "cells": rows,
              "strategy": dataclasses.asdict(r.strategy), "seconds": round(time.time() - t0, 1),
              "machine": machine(), "versions": versions(), "commit": git_commit()}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
