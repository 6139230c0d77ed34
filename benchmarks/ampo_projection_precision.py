"""How far the thesis's public code's projection is from the exact one, for the maps without a closed form.

    python benchmarks/ampo_projection_precision.py [--halvings 10 --rows 4096 --actions 3]

The public code projects by bisection with 10 halvings and then divides the policy by its sum; ours
runs 32 halvings (float precision) and does not renormalise (``AMPOConfig.projection_iters``,
``projection_renormalize``). For Tsallis 0.5, Tsallis 1.5 and sinh, mirror coordinates drawn from
N(0, s^2) at three scales s, the script prints |sum pi - 1| of ours and of the early-stopped bisection,
and the largest |pi - pi*| (pi* ours) of the early-stopped bisection with and without renormalising:
the size of the policy difference this setting makes, to set beside the differences between actions
that a policy update makes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

MAPS = (("tsallis", {"q": 0.5}), ("tsallis", {"q": 1.5}), ("sinh", {}))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--halvings", type=int, default=10, help="the early-stopped bisection's halvings (public code: 10)")
    p.add_argument("--rows", type=int, default=4096)
    p.add_argument("--actions", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    import jax.numpy as jnp
    import numpy as np

    from mpo.rl.ampo import projected_policy
    from mpo.rl.projections import potential

    rng = np.random.default_rng(args.seed)
    print(f"| map | scale of x | sum pi - 1, ours | sum pi - 1, {args.halvings} halvings | max pi - pi*, "
          f"{args.halvings} halvings | the same, renormalised |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, params in MAPS:
        pot = potential(name, **params)
        for scale in (0.5, 2.0, 5.0):
            x = jnp.asarray(rng.normal(size=(args.rows, args.actions)) * scale, jnp.float32)
            exact, stopped, renormalised = (np.exp(np.asarray(projected_policy(x, pot, n, r)[0]))
                                            for n, r in ((None, False), (args.halvings, False), (args.halvings, True)))
            label = name + "".join(f" {k} {v}" for k, v in params.items())
            print(f"| {label} | {scale} | {np.abs(exact.sum(-1) - 1).max():.1e} | {np.abs(stopped.sum(-1) - 1).max():.1e} | "
                  f"{np.abs(stopped - exact).max():.1e} | {np.abs(renormalised - exact).max():.1e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
