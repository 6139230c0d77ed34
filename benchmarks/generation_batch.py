"""Greedy generation on the verifiable-instruction bench's held-out prompts at several batch sizes,
side by side in one process (after an untimed warm-up pass): seconds, tokens per second, the rate against the first batch size, and
how many answers differ from the first batch size's (greedy answers should not depend on the batch).

    python benchmarks/generation_batch.py [--recipe recipes/bench_llm/ifeval_quick.yaml --prompts 48 --batch-sizes 16 48 16 24]

The prompts are the recipe's first ``--prompts`` held-out prompts, rendered with the model's chat
template and batched longest first, as ``eval.generate`` does; ``--max-new-tokens`` defaults to the
recipe's ``evaluation.max_new_tokens``. Nothing is written. The machine is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def generate(model, tokenizer, ids: list[list[int]], batch_size: int, cfg) -> tuple[dict[int, str], int, float]:
    """{prompt index: answer}, new tokens, seconds: the prompts longest first in batches of ``batch_size``."""
    import torch

    order = sorted(range(len(ids)), key=lambda i: -len(ids[i]))
    answers, tokens, t0 = {}, 0, time.perf_counter()
    for k in range(0, len(order), batch_size):
        idx = order[k:k + batch_size]
        batch = tokenizer.pad({"input_ids": [ids[i] for i in idx]}, return_tensors="pt")
        with torch.no_grad():
            out = model.generate(**batch, generation_config=cfg)
        new = out[:, batch["input_ids"].shape[1]:]
        tokens += int((new != tokenizer.pad_token_id).sum())
        for row, i in zip(new, idx):
            answers[i] = tokenizer.decode(row, skip_special_tokens=True).strip()
    return answers, tokens, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default=str(ROOT / "recipes/bench_llm/ifeval_quick.yaml"))
    ap.add_argument("--prompts", type=int, default=48, help="the first N held-out prompts")
    ap.add_argument("--batch-sizes", type=int, nargs="+", default=[16, 48, 24])
    ap.add_argument("--max-new-tokens", type=int, help="default: the recipe's evaluation.max_new_tokens")
    args = ap.parse_args(argv)

    import torch

    from bench_llm.ifeval_build import make_prompts
    from bench_llm.ifeval_recipe import load_recipe
    from eval.generate import GenerationSettings, ModelSource, generation_config, load_model, load_tokenizer, render_prompts
    from mpo.provenance import machine

    r = load_recipe(args.recipe)
    held = make_prompts(r)["held_out"][:args.prompts]
    spec = ModelSource(name_or_path=r.model, dtype="float32")
    tokenizer, model = load_tokenizer(spec), load_model(spec, "cpu")
    ids = [tokenizer(p, add_special_tokens=False)["input_ids"] for p in render_prompts(tokenizer, [x["prompt"] for x in held])]
    budget = args.max_new_tokens or r.evaluation.max_new_tokens
    m = machine()
    print(f"{m['cpu_model']} (family/model {m['cpu_family_model']}), {torch.get_num_threads()} torch threads; "
          f"{len(held)} prompts, {budget} new tokens")
    warm = generation_config(GenerationSettings(max_new_tokens=8, batch_size=max(args.batch_sizes)), tokenizer, model)
    generate(model, tokenizer, ids, max(args.batch_sizes), warm)  # untimed: the first calls pay for allocation
    first = None
    for bs in args.batch_sizes:
        cfg = generation_config(GenerationSettings(max_new_tokens=budget, batch_size=bs), tokenizer, model)
        model.generation_config = cfg
        answers, tokens, seconds = generate(model, tokenizer, ids, bs, cfg)
        if first is None:
            first = (bs, answers, seconds)
        differ = sum(answers[i] != first[1][i] for i in answers)
        print(json.dumps({"batch_size": bs, "seconds": round(seconds, 1), "new_tokens": tokens,
                          "tokens_per_s": round(tokens / seconds, 1), f"rate_vs_{first[0]}": round(first[2] / seconds, 3),
                          f"answers_differing_from_{first[0]}": differ}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
