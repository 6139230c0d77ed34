"""Two processes (torchrun, DDP over gloo on the CPU) against one, with the same global batch: the
loss curves of ``mpo train`` side by side.

    python benchmarks/llm_ddp_check.py --recipe recipes/llm/smollm2/dpo.yaml \\
        --data runs/bench_llm/ifeval_quick/data/base/train.jsonl --batch 4 --steps 8

One process trains with ``per_device_train_batch_size = batch``; two processes with ``batch / 2`` each.
Both shuffle with accelerate's seedable sampler (transformers' default), so the permutation is the
same, and accelerate hands process i the i-th of each pair of consecutive micro-batches: every optimizer
step sees the same pairs, and gradients are averaged by DDP. What is left is float summation order.

The two processes are started by ``torch.distributed.run``: ``accelerate launch --cpu --num_processes 2``
starts one process, not two (its CPU path leaves spawning to MPI), which an earlier version of this
script used and which trained one process on half the batch. The script refuses a run whose
``run.json`` does not record the number of processes it asked for.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def losses(run_dir: Path) -> dict[int, float]:
    out = {}
    for line in (run_dir / "metrics.jsonl").read_text().splitlines():
        m = json.loads(line)
        if "loss" in m and "step" in m:
            out[int(m["step"])] = float(m["loss"])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--recipe", default=str(ROOT / "recipes/llm/smollm2/dpo.yaml"))
    p.add_argument("--data", required=True, help="preference rows (JSON Lines)")
    p.add_argument("--batch", type=int, default=4, help="pairs per optimizer step (global)")
    p.add_argument("--steps", type=int, default=8)
    p.add_argument("--out", default=None, help="folder for the two runs (default: a temporary one)")
    p.add_argument("--json", help="also write the result to this file")
    args = p.parse_args(argv)
    if args.batch % 2:
        p.error("--batch must be even (two processes)")
    out = Path(args.out or tempfile.mkdtemp(prefix="mpo-ddp-"))
    common = [f"data.train.0.name={Path(args.data).resolve()}", f"stages.0.max_steps={args.steps}",
              "training.logging_steps=1", "training.gradient_accumulation_steps=1", f"training.save_steps={10**6}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1",
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    runs = {  # name: (command, run folder, processes run.json must record)
        "1 process": ([sys.executable, "-m", "mpo.cli", "train", args.recipe, *common, f"output_dir={out / 'one'}",
                       f"training.per_device_train_batch_size={args.batch}"], out / "one", 1),
        "2 processes": ([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "-m", "mpo.cli",
                         "train", args.recipe, *common, f"output_dir={out / 'two'}",
                         f"training.per_device_train_batch_size={args.batch // 2}"], out / "two", 2),
    }
    walls, curves = {}, {}
    for name, (cmd, run_dir, expected) in runs.items():
        t0 = time.perf_counter()
        res = subprocess.run(cmd, env=env, capture_output=True, text=True)
        walls[name] = time.perf_counter() - t0
        if res.returncode != 0:
            print(res.stderr[-4000:], file=sys.stderr)
            return 1
        ran = json.loads((run_dir / "run.json").read_text()).get("processes")
        if ran != expected:
            print(f"{name}: run.json records {ran} processes, expected {expected}", file=sys.stderr)
            return 1
        curves[name] = losses(run_dir)
    a, b = curves["1 process"], curves["2 processes"]
    steps = sorted(set(a) & set(b))
    diffs = [abs(a[s] - b[s]) for s in steps]
    rel = [d / max(abs(a[s]), 1e-12) for d, s in zip(diffs, steps)]
    for s in steps:
        print(f"step {s:3d}: 1 process {a[s]:.6f}   2 processes {b[s]:.6f}   diff {abs(a[s] - b[s]):.2e}")
    res = {"recipe": args.recipe, "data": args.data, "global_batch": args.batch, "steps": steps,
           "max_abs_diff": max(diffs), "max_rel_diff": max(rel), "wall_s": {k: round(v, 1) for k, v in walls.items()},
           "losses": {"one_process": [a[s] for s in steps], "two_processes": [b[s] for s in steps]}}
    print(f"max |diff| {res['max_abs_diff']:.2e} (relative {res['max_rel_diff']:.2e}) over {len(steps)} steps; wall "
          + ", ".join(f"{k} {v:.0f} s" for k, v in walls.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
