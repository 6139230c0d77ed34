"""TRL's fused LM head on CPU: every position scored (TRL's choice off Triton devices) against only the
completion positions (``llm.trainer.compact_scoring``, what MPOTrainer uses), side by side in one run.

    python benchmarks/lm_head_scoring.py --data runs/bench_llm/ifeval_quick/data/base/train.jsonl
    python benchmarks/lm_head_scoring.py --model HuggingFaceTB/SmolLM2-135M-Instruct --data rows.jsonl --batch 4

One policy forward and backward as MPOTrainer's training step runs it (LoRA r 16 on every linear layer,
chosen and rejected concatenated by TRL's collator, summed completion log-likelihoods), on the first
``--batches`` batches of the data, both ways, in an order that alternates from batch to batch. Prints each
batch's padded, real and completion token counts, both losses, whether every LoRA gradient is bit for bit
the same and the largest difference (relative to the largest entry), and the median ratio of the times
(compact / every position). Exit 1 if a loss differs or a gradient by more than 1e-5: not the same
computation; exit 2, naming the file or row, if the data or the model cannot be read (the data is
checked row by row by ``llm.data`` first). Nothing is downloaded.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_HUB_DISABLE_TELEMETRY", "1")
os.environ.setdefault("TQDM_DISABLE", "1")


def main(argv=None) -> int:
    from mpo.errors import MPOError

    try:
        return measure(argv)
    except MPOError as e:  # a missing or malformed data file, a model that cannot be loaded
        print(f"error: {e}", file=sys.stderr)
        return 2


def measure(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="smollm2-135m-instruct", help="a shipped name, a Hub id or a folder")
    p.add_argument("--data", required=True, help="preference rows (JSON Lines of prompt/chosen/rejected)")
    p.add_argument("--batch", type=int, default=4, help="pairs per step")
    p.add_argument("--max-length", type=int, default=256)
    p.add_argument("--lora-r", type=int, default=16)
    p.add_argument("--batches", type=int, default=4)
    p.add_argument("--rounds", type=int, default=2, help="passes over the batches")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", help="also write the measurements to this file")
    args = p.parse_args(argv)

    import torch
    from peft import LoraConfig
    from trl import DPOConfig

    import mpo
    from llm.data import prepare_dataset
    from llm.hf import load_causal_lm, load_tokenizer
    from llm.recipe import DatasetSpec
    from llm.trainer import MPOTrainer, compact_scoring
    from mpo.provenance import machine

    torch.set_num_threads(args.threads)
    data = prepare_dataset(DatasetSpec(name=args.data), seed=0, shuffle=False)  # checked row by row, before the model loads
    fix = "pass a shipped name, a folder, or a Hub id with the Hub reachable"
    tok = load_tokenizer(args.model, "--model", fix)
    model = load_causal_lm(args.model, "--model", fix, dtype=torch.float32)
    config = DPOConfig(output_dir=tempfile.mkdtemp(prefix="mpo-bench-"), per_device_train_batch_size=args.batch,
                       max_length=args.max_length, report_to="none", save_strategy="no", use_cpu=True,
                       disable_tqdm=True, seed=0)
    lora = LoraConfig(r=args.lora_r, lora_alpha=2 * args.lora_r, target_modules="all-linear", lora_dropout=0.0)
    trainer = MPOTrainer(model, args=config, train_dataset=data, processing_class=tok, peft_config=lora,
                         objective=mpo.objective("sft"))
    net = trainer.model
    net.train()
    params = [q for q in net.parameters() if q.requires_grad]
    loader = trainer.get_train_dataloader()
    batches = [b for _, b in zip(range(args.batches), loader)]

    def forward_backward(batch, compact):
        net.zero_grad(set_to_none=True)
        kwargs = {k: v for k, v in batch.items() if k != "completion_mask"}
        labels = batch["input_ids"].masked_fill(batch["completion_mask"] == 0, -100)
        t0 = time.perf_counter()
        with compact_scoring() if compact else contextlib.nullcontext():
            out = net(**kwargs, labels=labels, fused_lm_head=True, use_cache=False)
        loss = -(out.log_probs * batch["completion_mask"][:, 1:]).sum()
        loss.backward()
        return time.perf_counter() - t0, loss.detach().clone(), [q.grad.detach().clone() for q in params]

    times = {"every": [], "compact": []}
    identical, same_loss, worst = True, True, 0.0
    for r in range(args.rounds):
        for i, batch in enumerate(batches):
            order = ("every", "compact") if (i + r) % 2 == 0 else ("compact", "every")
            got = {}
            for way in order:
                dt, loss, grads = forward_backward(batch, compact=way == "compact")
                times[way].append(dt)
                got[way] = (loss, grads)
            (l0, g0), (l1, g1) = got["every"], got["compact"]
            same = all(torch.equal(a, b) for a, b in zip(g0, g1))
            identical &= same
            same_loss &= bool(torch.equal(l0, l1))
            grad_diff = max(float((a - b).abs().max() / b.abs().max().clamp(min=1e-30)) for a, b in zip(g0, g1))
            worst = max(worst, grad_diff)
            m = batch["completion_mask"]
            print(f"round {r + 1} batch {i + 1}: {tuple(batch['input_ids'].shape)} padded {m.numel()}, real "
                  f"{int(batch['attention_mask'].sum())}, completion {int(m.sum())}; every {times['every'][-1]:.2f} s, "
                  f"compact {times['compact'][-1]:.2f} s; loss {l0.item():.6f} / {l1.item():.6f}, gradients identical: {same} "
                  f"(largest difference {grad_diff:.1e} of the largest entry)", flush=True)
    ratio = statistics.median(c / e for e, c in zip(times["every"], times["compact"]))
    res = {"model": args.model, "data": args.data, "batch_pairs": args.batch, "lora_r": args.lora_r,
           "threads": torch.get_num_threads(), "machine": machine(),
           "seconds": times, "compact_over_every": ratio, "losses_identical": same_loss,
           "gradients_identical": bool(identical), "largest_gradient_difference": worst}
    print(f"\ncompact / every position: {ratio:.3f} (median over {len(times['every'])} forward-backward pairs); "
          f"losses identical: {same_loss}; gradients identical: {identical}, largest difference {worst:.1e} of the "
          f"largest entry")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0 if same_loss and worst <= 1e-5 else 1


if __name__ == "__main__":
    sys.exit(main())
