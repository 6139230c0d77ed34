"""The offline training inner loop (the bench's and a search's whole cost): agents trained per minute at
the quick start's scale, this tree against an earlier revision, side by side in one run.

Both trees run the same command, the quick start's training work (its 3 settings x 7 objectives x 5
agents, 256 rows, 12 epochs; evaluation cut to one episode, which the figure leaves out; ``--settings
base`` for a third of it, where the fixed cost of compiling weighs three times as much), ``mpo bench``
reading the same cached datasets, in the order baseline, current, current, baseline (so a drift in the
machine's load cancels). Each run's ``results.json`` gives the agents trained per minute of training
time; the ratio is current / baseline. The trees' trained weights are compared cell by cell: the hand-written
derivatives of the policy's swish and Gaussian head (bench_mujoco/policy.py) change gradients in their
last bits, which training grows, so the figure is |current - baseline| / |baseline - start|, the share
of what training moved that differs. The 1-episode returns are printed too, but evaluation's chaotic
rollouts make any weight difference a different episode; the returns are compared properly over the
quick start's 20 episodes x 5 agents in docs/bench.md.

    python benchmarks/inner_loop.py [--baseline 6e13c30] [--settings base mixed noisy-0.3] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_tree(tree: Path, out: Path, settings: list[str], cache: Path) -> dict:
    setting_yaml = "[" + ", ".join({"base": "{name: base, kind: base}", "mixed": "{name: mixed, kind: mixed}",
                                    "noisy-0.3": "{name: noisy-0.3, kind: noisy, flip: 0.3}"}[s]
                                   for s in settings) + "]"
    args = [str(ROOT / "recipes" / "mujoco" / "quickstart.yaml"), f"settings={setting_yaml}", f"output_dir={out}",
            f"dataset.cache_dir={cache}", "evaluation.episodes=1", "evaluation.reference_agents=false"]
    env = {**os.environ, "PYTHONPATH": str(tree), "TQDM_DISABLE": "1"}
    # the runner itself, not the CLI: the installed entry points name this tree's command modules
    code = ("import sys\n"
            "try:\n    from bench_mujoco.xla_cpu import pin_xla_cpu\n"
            "except ImportError:  # a tree from before bench_mujoco/xla_cpu.py\n"
            "    from bench_mujoco.offline import pin_xla_cpu\n"
            "pin_xla_cpu()\nfrom bench_mujoco.runner import run\nrun(sys.argv[1], sys.argv[2:])")
    t0 = time.time()
    p = subprocess.run([sys.executable, "-c", code, *args], cwd=tree, env=env, capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(f"{tree}: mpo bench failed\n{p.stderr[-3000:]}")
    res = json.loads((out / "results.json").read_text())
    return {"wall_s": round(time.time() - t0, 1), **res["timing_this_session"],
            "cells": {(c["setting"], c["objective"]): c["mean"] for c in res["cells"]},
            "params": {str(f.parent.relative_to(out)): _policy_vector(f) for f in out.glob("cells/*/*/params.safetensors")}}


def _policy_vector(path: Path):
    """A params file's MLP weights (every agent's, for a cell's stack), as one float64 vector."""
    import numpy as np
    from safetensors.numpy import load_file

    t = load_file(str(path))
    return np.concatenate([t[k].ravel() for k in sorted(t) if k.startswith("policy/")]).astype(np.float64)


def parameter_differences(base: dict, cur: dict) -> dict:
    """Per cell: |current - baseline| / |baseline - start| over the agents' trained weights, the share of
    what training moved that differs between the trees (0: identical; rounding differences in the
    gradients grow through 12 epochs of Adam, and evaluation's chaotic rollouts grow them into
    different episodes, so a 1-episode return difference says nothing)."""
    import numpy as np

    start = _policy_vector(ROOT / "bench_mujoco" / "experts" / "ant_original" / "policy.safetensors")
    out = {}
    for cell, b in base.items():
        if cell in cur:
            moved = np.linalg.norm(b - np.tile(start, b.size // start.size))
            out[cell] = float(f"{np.linalg.norm(cur[cell] - b) / moved:.3g}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="6e13c30", help="the revision to compare with (default: before the speed-ups)")
    ap.add_argument("--settings", nargs="+", default=["base", "mixed", "noisy-0.3"], choices=["base", "mixed", "noisy-0.3"],
                    help="the quick start's settings to train (default: all three, the quick start's work)")
    ap.add_argument("--rounds", type=int, default=2, help="baseline-current pairs, alternating (default 2)")
    ap.add_argument("--cache", default=str(ROOT / "runs" / "bench_cache"))
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        base_tree = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base_tree), args.baseline],
                       check=True, capture_output=True)
        try:
            order = []
            for r in range(args.rounds):
                order += [("baseline", base_tree), ("current", ROOT)] if r % 2 == 0 else [("current", ROOT), ("baseline", base_tree)]
            runs = {"baseline": [], "current": []}
            for i, (name, tree) in enumerate(order):
                res = run_tree(tree, Path(tmp) / f"run{i}-{name}", args.settings, Path(args.cache))
                runs[name].append(res)
                print(f"{name:9s} {res['agents_trained_per_minute']:6.1f} agents/min  (train {res['train_s']:.0f} s)",
                      file=sys.stderr)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base_tree)], capture_output=True)

    def mean(name):
        v = [r["agents_trained_per_minute"] for r in runs[name]]
        return sum(v) / len(v)

    cells_b, cells_c = runs["baseline"][0]["cells"], runs["current"][0]["cells"]
    diffs = {f"{s} / {o}": round(cells_c[(s, o)] - cells_b[(s, o)], 4) for (s, o) in cells_b}
    print(json.dumps({
        "baseline": args.baseline, "settings": args.settings, "rounds": args.rounds,
        "agents_per_minute": {"baseline": round(mean("baseline"), 2), "current": round(mean("current"), 2)},
        "ratio": round(mean("current") / mean("baseline"), 3),
        "per_run": {k: [r["agents_trained_per_minute"] for r in v] for k, v in runs.items()},
        "return_difference_current_minus_baseline": diffs,
        "parameter_difference_over_training_step": parameter_differences(runs["baseline"][0]["params"],
                                                                         runs["current"][0]["params"]), "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    }, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
