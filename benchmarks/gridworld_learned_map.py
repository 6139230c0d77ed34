"""Chapter 4 at CPU scale: a mirror map for tabular PMD learned by OpenAI-ES on Grid-World, against the
negative entropy and l2 on held-out configurations, and the step-size sweep that qualifies it.

Open-ES (``mpo.es``, chapter 4's per-pair rank shaping) over ``mpo.rl.learned_maps``'s phi, started at
the negative entropy; fitness = the value mu . V^T PMD reaches after T = 64 exact-Q iterations at
eta 0.1 on one of 64 training configurations (``random_config(0..63, shape=(5, 5), n_objects=2)``,
100 states; antithetic partners share theirs). Then the strategy's mean is evaluated on 16 held-out
configurations (seeds 1000-1015) beside negentropy and l2 at the same eta, and those two at larger
step sizes. Prints the table; takes about 2.5 minutes on 2 cores.

    python benchmarks/gridworld_learned_map.py [--generations 30] [--init negentropy]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def mean_se(v):
    v = np.asarray(v, np.float64)
    return f"{v.mean():.4f} +- {v.std(ddof=1) / np.sqrt(v.size):.4f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--init", default="negentropy", choices=["negentropy", "l2"])
    args = ap.parse_args(argv)

    from mpo.es import StrategySpec, search
    from mpo.rl import learned_maps as lm
    from mpo.rl.gridworld import random_config, tabular_model
    from mpo.rl.pmd_jax import run_pmd_batch

    t0 = time.time()
    grid = lambda s: tabular_model(random_config(s, shape=(5, 5), n_objects=2))  # noqa: E731
    train, test = [grid(s) for s in range(64)], [grid(1000 + s) for s in range(16)]
    etas = np.full(64, 0.1)
    spec = StrategySpec("open_es", 32, sigma=0.3, sigma_decay=0.995, learning_rate=0.05, shaping="pair_rank")
    with tempfile.TemporaryDirectory() as tmp:
        res = search(lm.fitness_fn(train, etas), lm.theta0(args.init), spec, generations=args.generations, seed=0,
                     folder=tmp, show_progress=True)
    es_s = time.time() - t0
    learned = lm.run_learned(res.mean, test, etas)[:, -1]
    print(f"held-out final value mu . V^64 over 16 configurations (ES {es_s:.0f} s, {args.generations} generations, "
          f"init {args.init}):")
    print(f"  learned, eta 0.1      {mean_se(learned)}")
    for eta in (0.1, 0.3, 1.0, 3.0):
        for name in ("negentropy", "l2"):
            v = run_pmd_batch(test, name, np.full(64, eta)).value[:, -1]
            extra = f"   learned - it: {mean_se(learned - v)} (paired), learned wins {int((learned > v).sum())}/16" \
                if eta == 0.1 else ""
            print(f"  {name:10s} eta {eta:<4}  {mean_se(v)}{extra}")
    print(f"  learned theta: {np.round(res.mean, 3).tolist()}")
    print(f"wall {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
