"""What ``mpo bench-llm --workers N`` buys: LoRA training steps on the verifiable-instruction bench's
model, one process using every core against N processes at once sharing the cores out, in one run.

    python benchmarks/parallel_cells.py [--workers 2 --steps 4 --batch 8 --length 180]

Each process loads the model (SmolLM2-135M-Instruct by default, ``--model``), wraps it in LoRA (r 16,
every linear layer, as ``recipes/llm/smollm2/_base.yaml``) and times ``--steps`` optimizer steps on a
fixed batch of random tokens (``--batch`` sequences of ``--length``), after one untimed step. First one
process with ``cores`` torch threads, then ``--workers`` processes started together with ``cores //
workers`` threads each. Printed (one JSON line each): seconds per step of every process and the
throughput in steps per second of the whole machine, and their ratio, N processes against one.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def steps(model_name: str, n: int, batch: int, length: int) -> list[float]:
    """Seconds of each of ``n`` timed LoRA training steps (one untimed first)."""
    import torch
    from peft import LoraConfig, get_peft_model
    from transformers import AutoModelForCausalLM

    from llm import shipped

    torch.manual_seed(0)
    model = AutoModelForCausalLM.from_pretrained(shipped.resolve(model_name), dtype=torch.float32)
    model = get_peft_model(model, LoraConfig(r=16, lora_alpha=32, target_modules="all-linear", lora_dropout=0.0))
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    x = torch.randint(0, model.config.vocab_size, (batch, length))
    out = []
    for _ in range(n + 1):
        t0 = time.perf_counter()
        model(input_ids=x, labels=x).loss.backward()
        opt.step()
        opt.zero_grad()
        out.append(time.perf_counter() - t0)
    return out[1:]


def launch(threads: int, args) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "TQDM_DISABLE": "1"}
    return subprocess.Popen([sys.executable, __file__, "--child", "--model", args.model, "--steps", str(args.steps),
                             "--batch", str(args.batch), "--length", str(args.length)],
                            env=env, stdout=subprocess.PIPE, text=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="smollm2-135m-instruct")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--length", type=int, default=180)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        import torch

        print(json.dumps({"threads": torch.get_num_threads(), "seconds": steps(args.model, args.steps, args.batch, args.length)}))
        return 0

    from mpo.provenance import machine

    cores = len(os.sched_getaffinity(0))
    m = machine()
    print(f"{m['cpu_model']} (family/model {m['cpu_family_model']}), {cores} cores; {args.batch} x {args.length} tokens a step")
    rates = {}
    for procs in (1, args.workers):
        children = [launch(max(1, cores // procs), args) for _ in range(procs)]
        docs = [json.loads(c.communicate()[0].strip().splitlines()[-1]) for c in children]
        per_step = [sum(d["seconds"]) / len(d["seconds"]) for d in docs]
        rates[procs] = sum(1.0 / s for s in per_step)
        print(json.dumps({"processes": procs, "threads_each": docs[0]["threads"],
                          "seconds_per_step": [round(s, 2) for s in per_step], "steps_per_second": round(rates[procs], 4)}))
    print(json.dumps({f"throughput_{args.workers}_against_1": round(rates[args.workers] / rates[1], 3)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
