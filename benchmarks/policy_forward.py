"""The policy forward and backward of a training step, three ways side by side in one run:

* ``every``: TRL's padded rows, its fused LM head scoring every position (TRL's choice off Triton devices);
* ``compact``: TRL's padded rows, the head scoring only the completion positions
  (``llm.trainer.compact_scoring``, what MPOTrainer does on CPU);
* ``shared``: one row per pair, its prompt computed once for both answers, compact scoring
  (``llm.shared_prompt``, MPOTrainer with ``shared_prompt=True``);
* ``shared-bf16``: ``shared`` under bf16 autocast (``training.precision: bf16``);
* ``shared-bf16-sum-fp32``: the same with the LoRA layers' sums in fp32 (``training.lora_sum_fp32``,
  ``llm.lora_precision``). The bf16 ways are not the same computation, so they are left out of the
  exit-1 check and reported by their gradient's cosine with the first way's gradient and the largest
  difference of a sequence's log-likelihood (nats).

    python benchmarks/policy_forward.py --data runs/bench_llm/ifeval_quick/data/base/train.jsonl
    python benchmarks/policy_forward.py --ways compact shared --data rows.jsonl --model HuggingFaceTB/SmolLM2-135M-Instruct
    python benchmarks/policy_forward.py --ways shared shared-bf16 shared-bf16-sum-fp32 --data rows.jsonl --adapter RUN

Each way is ``MPOTrainer.policy_forward`` (the trainer's own code) followed by the backward of the summed
completion log-likelihoods, with LoRA r ``--lora-r`` on every linear layer, on the first ``--batches``
batches of the data, in an order that rotates from batch to batch. ``--adapter`` starts from a trained
LoRA adapter instead of a fresh one (B = 0, where the adapter changes nothing yet) and also reports what
the adapter does, each way: its effect on the pairs' margins (the chosen minus the rejected answer's
log-likelihood, with the adapter minus without), as a share of the first way's. A fresh adapter cannot
show what bf16 does to a trained one's small corrections, rounded against the base layers' outputs.

Prints each batch's token counts (TRL's padded positions, the real ones, the packed rows' positions, the
completion tokens), each way's time, loss and largest gradient difference from the first way (relative to the largest entry), and the
median ratio of each way's time to the first's. Exit 1 if a loss differs from the first way's by more
than 1e-5 of it or a gradient by more than 1e-4 of the largest entry (float32 rounding is well below
both): not the same computation. Exit 2, naming the file or row, if the data or the model cannot be
read (the data is checked row by row by ``llm.data`` first). Nothing is downloaded.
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
from unittest import mock

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_HUB_DISABLE_TELEMETRY", "1")
os.environ.setdefault("TQDM_DISABLE", "1")

WAYS = ("every", "compact", "shared", "shared-bf16", "shared-bf16-sum-fp32")
EXACT = ("every", "compact", "shared")  # the same computation: held to the tolerances below
LOSS_TOLERANCE, GRADIENT_TOLERANCE = 1e-5, 1e-4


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
    p.add_argument("--ways", nargs="+", choices=WAYS, default=list(EXACT), help="the first is the baseline")
    p.add_argument("--batch", type=int, default=4, help="pairs per step")
    p.add_argument("--max-length", type=int, default=256)
    p.add_argument("--lora-r", type=int, default=16)
    p.add_argument("--adapter", help="a trained LoRA adapter: an mpo train run folder (its adapter/) or a PEFT folder")
    p.add_argument("--batches", type=int, default=4)
    p.add_argument("--rounds", type=int, default=2, help="passes over the batches")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", help="also write the measurements to this file")
    args = p.parse_args(argv)
    ways = list(dict.fromkeys(args.ways))

    import torch
    from peft import LoraConfig
    from trl import DPOConfig

    import llm.trainer
    import mpo
    from llm.data import prepare_dataset
    from llm.hf import load_causal_lm, load_tokenizer
    from llm.lora_precision import keep_lora_sums_fp32
    from llm.recipe import DatasetSpec
    from llm.shared_prompt import pack
    from llm.trainer import MPOTrainer
    from mpo.provenance import machine

    torch.set_num_threads(args.threads)
    data = prepare_dataset(DatasetSpec(name=args.data), seed=0, shuffle=False)  # checked row by row, before the model loads
    adapter = adapter_folder(Path(args.adapter)) if args.adapter else None  # checked before the model loads too
    fix = "pass a shipped name, a folder, or a Hub id with the Hub reachable"
    tok = load_tokenizer(args.model, "--model", fix)
    model = load_causal_lm(args.model, "--model", fix, dtype=torch.float32)
    lora = LoraConfig(r=args.lora_r, lora_alpha=2 * args.lora_r, target_modules="all-linear", lora_dropout=0.0)
    if adapter is not None:
        from peft import PeftModel

        model, lora = PeftModel.from_pretrained(model, str(adapter), is_trainable=True), None
    config = DPOConfig(output_dir=tempfile.mkdtemp(prefix="mpo-bench-"), per_device_train_batch_size=args.batch,
                       max_length=args.max_length, report_to="none", save_strategy="no", use_cpu=True,
                       disable_tqdm=True, seed=0)
    trainer = MPOTrainer(model, args=config, train_dataset=data, processing_class=tok, peft_config=lora,
                         objective=mpo.objective("simpo"),
                         shared_prompt=any(w.startswith("shared") for w in ways))  # both sides scored
    net = trainer.model
    net.train()
    params = [q for q in net.parameters() if q.requires_grad]
    batches = [b for _, b in zip(range(args.batches), trainer.get_train_dataloader())]

    @contextlib.contextmanager
    def numerics(way):
        """The way's scoring, layout and precision. Trainer.train's accelerator wraps the forward in this
        autocast under training.precision: bf16."""
        trainer.shared_prompt = way.startswith("shared")
        every = mock.patch.object(llm.trainer, "compact_scoring", contextlib.nullcontext)
        hooks = keep_lora_sums_fp32(net) if way.endswith("sum-fp32") else []
        try:
            with every if way == "every" else contextlib.nullcontext(), \
                    torch.autocast("cpu", dtype=torch.bfloat16, enabled="bf16" in way):
                yield
        finally:
            for h in hooks:
                h.remove()

    def forward_backward(batch, way):
        net.zero_grad(set_to_none=True)
        t0 = time.perf_counter()
        with numerics(way):
            out = trainer.policy_forward(net, batch)
        per_sequence = (out.log_probs * batch["completion_mask"][:, 1:]).sum(-1)
        loss = -per_sequence.sum()
        loss.backward()
        return (time.perf_counter() - t0, loss.detach().clone(), [q.grad.detach().clone() for q in params],
                per_sequence.detach().clone())

    def adapter_margins(batch, way, with_adapter):
        """Each pair's margin (chosen minus rejected completion log-likelihood), untimed, no gradient."""
        off = contextlib.nullcontext() if with_adapter else net.disable_adapter()
        with torch.no_grad(), off, numerics(way):
            out = trainer.policy_forward(net, batch)
        seq = (out.log_probs.float() * batch["completion_mask"][:, 1:]).sum(-1)
        half = seq.shape[0] // 2
        return seq[:half] - seq[half:]

    times = {w: [] for w in ways}
    loss_diff = {w: 0.0 for w in ways}
    grad_diff = {w: 0.0 for w in ways}
    cosine = {w: 1.0 for w in ways}  # the lowest over the batches
    nats = {w: 0.0 for w in ways}    # the largest difference of one sequence's log-likelihood
    tokens = []
    effect = {w: [] for w in ways}  # --adapter: each pair's margin with the adapter minus without, first round
    for r in range(args.rounds):
        for i, batch in enumerate(batches):
            k = (i + r) % len(ways)
            got = {}
            for way in ways[k:] + ways[:k]:
                dt, loss, grads, seqs = forward_backward(batch, way)
                times[way].append(dt)
                got[way] = (loss, grads, seqs)
                if args.adapter and r == 0:
                    effect[way] += (adapter_margins(batch, way, True) - adapter_margins(batch, way, False)).tolist()
            l0, g0, s0 = got[ways[0]]
            for way in ways[1:]:
                l1, g1, s1 = got[way]
                flat0, flat1 = torch.cat([a.flatten() for a in g0]), torch.cat([b.flatten() for b in g1])
                cosine[way] = min(cosine[way], float(flat0 @ flat1 / (flat0.norm() * flat1.norm()).clamp(min=1e-30)))
                nats[way] = max(nats[way], float((s1 - s0).abs().max()))
                loss_diff[way] = max(loss_diff[way], float((l1 - l0).abs() / l0.abs().clamp(min=1e-30)))
                grad_diff[way] = max(grad_diff[way], max(float((a - b).abs().max() / a.abs().max().clamp(min=1e-30))
                                                         for a, b in zip(g0, g1)))
            m = batch["completion_mask"]
            packed = pack(batch["input_ids"], batch["attention_mask"], m)
            count = {"padded": m.numel(), "real": int(batch["attention_mask"].sum()),
                     "packed": None if packed is None else packed.input_ids.numel(), "completion": int(m.sum())}
            tokens.append(count)
            each = ", ".join(f"{w} {times[w][-1]:.2f} s (loss {got[w][0].item():.6f})" for w in ways)
            print(f"round {r + 1} batch {i + 1}: {tuple(batch['input_ids'].shape)} positions: padded {count['padded']}, "
                  f"real {count['real']}, packed {count['packed']}, completion {count['completion']}; {each}", flush=True)
    ratios = {w: statistics.median(t / t0 for t0, t in zip(times[ways[0]], times[w])) for w in ways[1:]}
    same = all(loss_diff[w] <= LOSS_TOLERANCE and grad_diff[w] <= GRADIENT_TOLERANCE for w in ways[1:] if w in EXACT)
    res = {"model": args.model, "data": args.data, "batch_pairs": args.batch, "lora_r": args.lora_r,
           "threads": torch.get_num_threads(), "machine": machine(), "ways": ways, "seconds": times,
           "tokens": tokens, f"over_{ways[0]}": ratios, "largest_loss_difference": loss_diff,
           "largest_gradient_difference": grad_diff, "lowest_gradient_cosine": cosine,
           "largest_sequence_log_likelihood_difference": nats, "same_computation": same,
           "adapter": args.adapter, "adapter_margin_effect": effect if args.adapter else None,
           "shared_batches": {"packed": trainer.shared_prompt_batches[0], "kept_in_trl_layout": trainer.shared_prompt_batches[1]}}
    print()
    for w in ways[1:]:
        print(f"{w} / {ways[0]}: {ratios[w]:.3f} (median over {len(times[w])} batches); largest loss difference "
              f"{loss_diff[w]:.1e} of the loss, gradient difference {grad_diff[w]:.1e} of the largest entry, "
              f"gradient cosine {cosine[w]:.6f}, sequence log-likelihood {nats[w]:.3f} nats")
    if args.adapter:
        base = statistics.fmean(effect[ways[0]])
        for w in ways:
            share = statistics.fmean(effect[w]) / base if base else float("nan")
            print(f"adapter's effect on the pair margins, {w}: mean {statistics.fmean(effect[w]):.3f} nats over "
                  f"{len(effect[w])} pairs, {share:.3f} of {ways[0]}'s")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0 if same else 1


def adapter_folder(path: Path) -> Path:
    """The PEFT adapter folder ``--adapter`` names: a run folder's adapter/, or the folder itself."""
    from mpo.errors import ConfigError

    folder = path / "adapter" if (path / "adapter").is_dir() else path
    if not (folder / "adapter_config.json").is_file():
        raise ConfigError(f"--adapter {path}: no adapter_config.json there or in its adapter/; pass an mpo train run "
                          f"folder or a PEFT adapter folder")
    return folder


if __name__ == "__main__":
    sys.exit(main())
