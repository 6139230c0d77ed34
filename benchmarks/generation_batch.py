"""Greedy generation on the verifiable-instruction bench's held-out prompts at several batch sizes and
weight dtypes, side by side in one process (after an untimed warm-up pass per dtype): seconds, tokens
per second, the rate against the first setting, how many answers differ from the first setting's, and
how many prompt-level strict verdicts of IFEval's checkers (greedy answers should not depend on the
batch; a dtype's rounding may change some).

    python benchmarks/generation_batch.py [--recipe recipes/bench_llm/ifeval_quick.yaml --prompts 48 --batch-sizes 16 48 16 24]
    python benchmarks/generation_batch.py --run runs/bench_llm/ifeval_grid/cells/dpo/base/seed-0 --prompts 100 \\
        --batch-sizes 48 --dtypes float32 bfloat16 float32 bfloat16

The prompts are the recipe's first ``--prompts`` held-out prompts, rendered with the model's chat
template and batched longest first, as ``eval.generate`` does; ``--max-new-tokens`` defaults to the
recipe's ``evaluation.max_new_tokens``. The model is the recipe's start model, or with ``--run`` an
``mpo train`` run folder's (its LoRA merged, as the bench's cells generate). Each dtype loads the
weights in that dtype (``eval generate --dtype``). Nothing is written. The machine is printed with the
figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DTYPES = ("float32", "bfloat16")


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


def strict_verdicts(held: list[dict], answers: dict[int, str]) -> list[bool]:
    """Each prompt's prompt-level strict verdict (every instruction followed), by IFEval's checkers."""
    from bench_llm.ifeval_checkers import score

    return [all(score(x, answers[i])["strict"]) for i, x in enumerate(held)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default=str(ROOT / "recipes/bench_llm/ifeval_quick.yaml"))
    ap.add_argument("--run", help="an mpo train run folder to generate with (default: the recipe's start model)")
    ap.add_argument("--prompts", type=int, default=48, help="the first N held-out prompts")
    ap.add_argument("--batch-sizes", type=int, nargs="+", default=[16, 48, 24])
    ap.add_argument("--dtypes", nargs="+", choices=DTYPES, default=["float32"],
                    help="weight dtypes; every batch size runs at each, in this order")
    ap.add_argument("--max-new-tokens", type=int, help="default: the recipe's evaluation.max_new_tokens")
    args = ap.parse_args(argv)

    import torch

    from bench_llm.ifeval_build import make_prompts
    from bench_llm.ifeval_recipe import load_recipe
    from eval.generate import GenerationSettings, ModelSource, generation_config, load_model, load_tokenizer, render_prompts, spec_from_run
    from mpo.provenance import machine

    r = load_recipe(args.recipe)
    held = make_prompts(r)["held_out"][:args.prompts]
    budget = args.max_new_tokens or r.evaluation.max_new_tokens
    m = machine()
    print(f"{m['cpu_model']} (family/model {m['cpu_family_model']}), {torch.get_num_threads()} torch threads; "
          f"{len(held)} prompts, {budget} new tokens; model {args.run or r.model}")
    first, loaded = None, {}
    for dtype in args.dtypes:
        if dtype not in loaded:  # each dtype loaded once and warmed up once, untimed
            spec = spec_from_run(args.run, dtype=dtype) if args.run else ModelSource(name_or_path=r.model, dtype=dtype)
            tokenizer, model = load_tokenizer(spec), load_model(spec, "cpu")
            ids = [tokenizer(p, add_special_tokens=False)["input_ids"]
                   for p in render_prompts(tokenizer, [x["prompt"] for x in held])]
            warm = generation_config(GenerationSettings(max_new_tokens=8, batch_size=max(args.batch_sizes)), tokenizer, model)
            generate(model, tokenizer, ids, max(args.batch_sizes), warm)  # the first calls pay for allocation
            loaded[dtype] = (tokenizer, model, ids)
        tokenizer, model, ids = loaded[dtype]
        for bs in args.batch_sizes:
            cfg = generation_config(GenerationSettings(max_new_tokens=budget, batch_size=bs), tokenizer, model)
            model.generation_config = cfg
            answers, tokens, seconds = generate(model, tokenizer, ids, bs, cfg)
            verdicts = strict_verdicts(held, answers)
            if first is None:
                first = (f"{dtype}@{bs}", answers, seconds, verdicts)
            name = first[0]
            print(json.dumps({"dtype": dtype, "batch_size": bs, "seconds": round(seconds, 1), "new_tokens": tokens,
                              "tokens_per_s": round(tokens / seconds, 1), "prompt_strict": round(100 * sum(verdicts) / len(verdicts), 1),
                              f"rate_vs_{name}": round(first[2] / seconds, 3),
                              f"answers_differing_from_{name}": sum(answers[i] != first[1][i] for i in answers),
                              f"verdicts_differing_from_{name}": sum(a != b for a, b in zip(verdicts, first[3]))}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
