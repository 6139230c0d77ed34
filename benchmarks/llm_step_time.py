"""Training-step time of MPOTrainer against TRL's DPOTrainer, side by side in one run.

    python benchmarks/llm_step_time.py [--hidden 128 --layers 4 --batch 8 --steps 20 --rounds 5 --free simpo]
    python benchmarks/llm_step_time.py --model smollm2-135m-instruct --data runs/bench_llm/ifeval_quick/data/base/train.jsonl \
        --batch 4 --lora-r 16 --max-length 256 --steps 4 --rounds 3 --threads 2

Three or more trainers on the same model (default: a tiny Llama with random weights, built here; ``--model``: a
real one, a shipped name, a Hub id or a folder), the same LoRA settings and the same preference data
(default: tests/tiny_lm.py's synthetic rows; ``--data``: a JSON Lines file of prompt/chosen/rejected):

    trl-dpo     trl.DPOTrainer, loss_type="sigmoid", its steps inside ``llm.trainer.compact_scoring`` as
                MPOTrainer's are (so the ratio is the trainer's own cost; ``--trl-as-shipped``: TRL's
                every-position LM-head scoring on CPU, whose cost benchmarks/policy_forward.py measures)
    mpo-dpo     llm.MPOTrainer with mpo.objective("dpo")          (goal: <= 1.03 x trl-dpo)
    mpo-<free>  llm.MPOTrainer with a reference-free objective    (goal: <= 0.75 x dpo: no reference pass)
    mpo-dpo-shared  with ``--shared-prompt``: MPOTrainer(dpo, shared_prompt=True), each pair one row
    mpo-dpo@P   with ``--other-precision P``: MPOTrainer(dpo) at precision P (the others at ``--precision``),
                and mpo-dpo-shared@P too with ``--shared-prompt``
    <dpo>+sum-fp32  with ``--lora-sum-fp32``: mpo-dpo (mpo-dpo-shared with ``--shared-prompt``) with the LoRA
                layers' sums in fp32 under autocast (``training.lora_sum_fp32``), timed against its twin

``--precision bf16`` runs every step under bf16 autocast, as ``training.precision: bf16`` does (fp32
weights and optimizer, bf16 matrix products); on a CPU it is fast only with bf16 instructions
(AVX512-BF16, AMX), which the printed machine line says.

A step is what ``Trainer.train`` runs per optimizer step: ``training_step`` (forward passes, loss, backward,
metrics) and the optimizer and scheduler steps. Steps of the trainers alternate one by one, in an
order that rotates every step, so load from other processes on a shared machine falls on all of them alike;
3 warm-up steps each are not timed. The printed ratios are medians over rounds of the per-round ratios of
median step times. Nothing is downloaded.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_HUB_DISABLE_TELEMETRY", "1")
os.environ.setdefault("TQDM_DISABLE", "1")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hidden", type=int, default=128)
    p.add_argument("--layers", type=int, default=4)
    p.add_argument("--batch", type=int, default=8, help="pairs per step")
    p.add_argument("--rows", type=int, default=256)
    p.add_argument("--steps", type=int, default=20, help="timed steps per trainer per round")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--free", default="simpo", help="the reference-free objective (simpo, cpo, orpo, ta_mpo, ...)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (default 1: tiny models gain nothing from more, and on a shared 2-core "
                        "machine 2 threads per process oversubscribe the cores and swing step times 30x; 0: torch's "
                        "default)")
    p.add_argument("--model", help="a real model instead of the tiny Llama (shipped name, Hub id or folder)")
    p.add_argument("--data", help="preference rows (JSON Lines) instead of the synthetic ones")
    p.add_argument("--lora-r", type=int, default=8)
    p.add_argument("--max-length", type=int, default=None)
    p.add_argument("--trl-as-shipped", action="store_true",
                   help="time DPOTrainer without compact_scoring (on CPU it then scores every position)")
    p.add_argument("--shared-prompt", action="store_true",
                   help="also time MPOTrainer(dpo) with shared_prompt=True (each pair's prompt computed once)")
    p.add_argument("--precision", choices=("fp32", "bf16"), default="fp32", help="every trainer's (autocast)")
    p.add_argument("--other-precision", choices=("fp32", "bf16"),
                   help="add MPOTrainer(dpo) at this precision, beside the others")
    p.add_argument("--lora-sum-fp32", action="store_true",
                   help="add MPOTrainer(dpo) with training.lora_sum_fp32 (shared prompts with --shared-prompt)")
    p.add_argument("--json", help="also write the measurements to this file")
    args = p.parse_args(argv)

    import torch
    from datasets import Dataset
    from peft import LoraConfig
    from trl import DPOConfig, DPOTrainer

    import mpo
    import tiny_lm
    from llm import MPOTrainer
    from llm.trainer import compact_scoring
    from mpo.provenance import machine

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.model:
        from transformers import AutoModelForCausalLM, AutoTokenizer

        from llm.shipped import resolve

        tok = AutoTokenizer.from_pretrained(resolve(args.model))
        base = AutoModelForCausalLM.from_pretrained(resolve(args.model), dtype=torch.float32)
    else:
        tok = tiny_lm.tiny_tokenizer()
        base = tiny_lm.tiny_llama(tok, seed=0, hidden=args.hidden, layers=args.layers)
    if args.data:
        rows = [json.loads(x) for x in Path(args.data).read_text().splitlines() if x.strip()]
        data = Dataset.from_list([{k: r[k] for k in ("prompt", "chosen", "rejected")} for r in rows])
    else:
        data = Dataset.from_list(tiny_lm.preference_rows(args.rows, seed=0))
    warmup = 3
    out = tempfile.mkdtemp(prefix="mpo-bench-")
    total = warmup + args.steps * args.rounds

    def config(precision=args.precision):
        return DPOConfig(output_dir=out, per_device_train_batch_size=args.batch, max_steps=total,
                         learning_rate=1e-4, bf16=precision == "bf16", activation_checkpointing=False, report_to="none",
                         save_strategy="no", use_cpu=not torch.cuda.is_available(), disable_tqdm=True, beta=0.1,
                         **({"max_length": args.max_length} if args.max_length else {}))

    def lora():
        return LoraConfig(r=args.lora_r, lora_alpha=2 * args.lora_r, target_modules="all-linear", lora_dropout=0.0)

    trainers = {
        "trl-dpo": DPOTrainer(copy.deepcopy(base), args=config(), train_dataset=data, processing_class=tok,
                              peft_config=lora()),
        "mpo-dpo": MPOTrainer(copy.deepcopy(base), args=config(), train_dataset=data, processing_class=tok,
                              peft_config=lora(), objective=mpo.objective("dpo", beta=0.1)),
        f"mpo-{args.free}": MPOTrainer(copy.deepcopy(base), args=config(), train_dataset=data, processing_class=tok,
                                       peft_config=lora(), objective=mpo.objective(args.free)),
    }
    if args.shared_prompt:
        trainers["mpo-dpo-shared"] = MPOTrainer(copy.deepcopy(base), args=config(), train_dataset=data,
                                                processing_class=tok, peft_config=lora(),
                                                objective=mpo.objective("dpo", beta=0.1), shared_prompt=True)
    # at the other precision: MPOTrainer(dpo), and with --shared-prompt its shared-prompt twin too
    others = {f"{n}@{args.other_precision}": n for n in ("mpo-dpo", "mpo-dpo-shared")
              if args.other_precision and n in trainers}
    for o, n in others.items():
        trainers[o] = MPOTrainer(copy.deepcopy(base), args=config(args.other_precision), train_dataset=data,
                                 processing_class=tok, peft_config=lora(), objective=mpo.objective("dpo", beta=0.1),
                                 shared_prompt=n == "mpo-dpo-shared")
    twin = "mpo-dpo-shared" if args.shared_prompt else "mpo-dpo"
    if args.lora_sum_fp32:
        trainers[f"{twin}+sum-fp32"] = MPOTrainer(copy.deepcopy(base), args=config(), train_dataset=data,
                                                  processing_class=tok, peft_config=lora(),
                                                  objective=mpo.objective("dpo", beta=0.1),
                                                  shared_prompt=args.shared_prompt, lora_sum_fp32=True)
    names = list(trainers)
    free = names[2]
    device = "cuda" if torch.cuda.is_available() else "cpu"
    precision = {n: args.other_precision if n in others else args.precision for n in names}

    # One training step as Trainer.train runs it: training_step (forward, loss, backward, metrics), then
    # the optimizer and scheduler steps. Steps of the trainers alternate, in an order that rotates.
    batches, sync = {}, torch.cuda.synchronize if torch.cuda.is_available() else (lambda: None)
    for n, t in trainers.items():
        t.create_optimizer_and_scheduler(num_training_steps=total)
        t.state.max_steps, t.state.global_step = total, 0
        t.current_gradient_accumulation_steps = 1
        loader = t.get_train_dataloader()
        batches[n] = [b for _, b in zip(range(len(loader)), loader)]

    def step(n, i):
        t = trainers[n]
        inputs = batches[n][i % len(batches[n])]
        scoring = compact_scoring() if n == "trl-dpo" and not args.trl_as_shipped else contextlib.nullcontext()
        # Trainer.train's accelerator wraps the forward in this autocast; training_step alone does not
        autocast = torch.autocast(device, dtype=torch.bfloat16, enabled=precision[n] == "bf16")
        sync()
        t0 = time.perf_counter()
        with scoring, autocast:
            t.training_step(t.model, inputs)
        t.optimizer.step()
        t.lr_scheduler.step()
        t.model.zero_grad(set_to_none=True)
        t.state.global_step += 1
        sync()
        return time.perf_counter() - t0

    for i in range(warmup):
        for n in names:
            step(n, i)
    per_round = {n: [] for n in names}
    i = warmup
    for r in range(args.rounds):
        times = {n: [] for n in names}
        for _ in range(args.steps):
            order = names[i % len(names):] + names[:i % len(names)]
            for n in order:
                times[n].append(step(n, i))
            i += 1
        for n in names:
            per_round[n].append(statistics.median(times[n]))
            trainers[n]._metrics["train"].clear()
        print(f"round {r + 1}/{args.rounds}: " + ", ".join(f"{n} {per_round[n][-1] * 1e3:.1f} ms" for n in names),
              flush=True)

    def ratio(a, b):
        return statistics.median(x / y for x, y in zip(per_round[a], per_round[b]))

    res = {
        "device": device if device == "cuda" else f"cpu ({torch.get_num_threads()} threads)",
        "machine": machine(), "precision": precision,
        "model": ({"name": args.model} if args.model else {"hidden": args.hidden, "layers": args.layers})
        | {"batch_pairs": args.batch, "lora_r": args.lora_r, "data": args.data or "tiny_lm.preference_rows"},
        "trl_dpo_scoring": "every position (as shipped)" if args.trl_as_shipped else "compact_scoring",
        "median_step_ms": {n: statistics.median(v) * 1e3 for n, v in per_round.items()},
        "mpo_dpo_over_trl_dpo": ratio("mpo-dpo", "trl-dpo"),
        f"{free}_over_mpo_dpo": ratio(free, "mpo-dpo"),
        f"{free}_over_trl_dpo": ratio(free, "trl-dpo"),
        **({"mpo_dpo_shared_over_trl_dpo": ratio("mpo-dpo-shared", "trl-dpo"),
            "mpo_dpo_shared_over_mpo_dpo": ratio("mpo-dpo-shared", "mpo-dpo")} if args.shared_prompt else {}),
        "other_precision_over_precision": {o: ratio(o, n) for o, n in others.items()},
        **({"lora_sum_fp32_over_plain": ratio(f"{twin}+sum-fp32", twin)} if args.lora_sum_fp32 else {}),
        "reference_forward_passes": {n: getattr(t, "reference_forward_passes", None) for n, t in trainers.items()},
        "rounds": args.rounds, "steps_per_round": args.steps,
    }
    what = args.model or f"tiny Llama hidden {args.hidden} x {args.layers} layers"
    print(f"\n{res['device']}, {what}, {args.batch} pairs per step, LoRA r {args.lora_r}; {args.rounds} rounds x "
          f"{args.steps} steps; {args.precision}")
    m = res["machine"]
    print(f"{m['cpu_model']} {m['cpu_family_model']}, {m['cpus']} CPUs, flags {' '.join(m['cpu_flags'])}")
    for n, v in res["median_step_ms"].items():
        print(f"  {n:<15} {v:8.1f} ms/step")
    print(f"MPOTrainer(dpo) / DPOTrainer:          {res['mpo_dpo_over_trl_dpo']:.3f}   (goal <= 1.03)")
    print(f"MPOTrainer({args.free}) / MPOTrainer(dpo):  {res[f'{free}_over_mpo_dpo']:.3f}   (goal <= 0.75)")
    print(f"MPOTrainer({args.free}) / DPOTrainer:       {res[f'{free}_over_trl_dpo']:.3f}")
    if args.shared_prompt:
        print(f"MPOTrainer(dpo, shared_prompt) / DPOTrainer:      {res['mpo_dpo_shared_over_trl_dpo']:.3f}")
        print(f"MPOTrainer(dpo, shared_prompt) / MPOTrainer(dpo): {res['mpo_dpo_shared_over_mpo_dpo']:.3f}")
    for o, n in others.items():
        print(f"{n} at {args.other_precision} / at {args.precision}: {res['other_precision_over_precision'][o]:.3f}")
    if args.lora_sum_fp32:
        print(f"{twin} with LoRA sums in fp32 / without: {res['lora_sum_fp32_over_plain']:.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
