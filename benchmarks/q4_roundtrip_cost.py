"""What the shipped model's Q4_1 quantisation costs, estimated without the unquantised weights.

    python benchmarks/q4_roundtrip_cost.py [--seeds 3 --texts 40 --ifeval 100 --recipe recipes/bench_llm/ifeval_quick.yaml]

The wheel holds SmolLM2-135M-Instruct quantised (every linear layer Q4_1: blocks of 32 weights along
a row stored as min + k * d, k in 0..15; the tied embedding Q8_0: k * d, k in -127..127). The original
weights are not on this machine, so the round trip is measured by symmetry: a weight's quantisation
error is (close to) uniform within half a step of its grid point and unrelated to what the network
computes, so the dequantised model W and the original W0 differ as W and W + U(-d/2, d/2) do (the same
step d per block, read from W). The script adds that noise (``--seeds`` draws) and reports, against W:

- the log-likelihood per token of a fixed text set the model did not write (``--texts`` paragraphs of
  this project's docs/, up to 256 tokens each), mean and standard error of the paired difference;
- with ``--ifeval N``: IFEval's prompt-level strict accuracy on the first N held-out prompts of the
  verifiable-instruction bench recipe ``--recipe`` (the quick preset's by default, so N = 100 is its
  start row's prompt set), greedy, 96 new tokens, paired by prompt.

The differences estimate what the quantisation cost the original model (the same size, not the same
sign for every quantity). Machine and timings are printed.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import re
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def texts(n: int) -> list[str]:
    """Paragraphs of prose from docs/ (no tables, code or headings), in a fixed order."""
    out = []
    for p in sorted((ROOT / "docs").glob("*.md")):
        for block in re.split(r"\n\s*\n", p.read_text(encoding="utf-8")):
            b = block.strip()
            if len(b) > 300 and not b.startswith(("|", "#", "```", "    ", "-")):
                out.append(b)
    return out[:n]


def perturb(model, seed: int) -> None:
    """Add U(-d/2, d/2) to every quantised weight, d the block's step as GGUF's Q4_1 (linear layers) and
    Q8_0 (the tied embedding) define it, blocks of 32 along each row."""
    import torch

    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if p.ndim != 2:
                continue  # norms are stored as float32: no quantisation
            rows, cols = p.shape
            blocks = p.reshape(rows, cols // 32, 32)
            if "embed_tokens" in name:
                d = blocks.abs().amax(-1, keepdim=True) / 127.0
            else:
                d = (blocks.amax(-1, keepdim=True) - blocks.amin(-1, keepdim=True)) / 15.0
            noise = (torch.rand(blocks.shape, generator=g) - 0.5) * d
            p.add_(noise.reshape(rows, cols))


def nll_per_token(model, tok, paragraphs) -> list[float]:
    import torch

    out = []
    with torch.no_grad():
        for t in paragraphs:
            ids = tok(t, return_tensors="pt", truncation=True, max_length=256)["input_ids"]
            loss = model(input_ids=ids, labels=ids).loss
            out.append(float(loss))
    return out


def ifeval_strict(model, tok, held: list[dict], max_new_tokens: int = 96) -> list[bool]:
    import torch

    from bench_llm.ifeval_checkers import score

    tok.padding_side = "left"
    verdicts = []
    with torch.no_grad():
        for i in range(0, len(held), 16):
            batch = held[i:i + 16]
            chats = [tok.apply_chat_template([{"role": "user", "content": x["prompt"]}], tokenize=False,
                                             add_generation_prompt=True) for x in batch]
            enc = tok(chats, return_tensors="pt", padding=True, add_special_tokens=False)
            gen = model.generate(**enc, max_new_tokens=max_new_tokens, do_sample=False, pad_token_id=tok.pad_token_id)
            for x, row in zip(batch, gen):
                text = tok.decode(row[enc["input_ids"].shape[1]:], skip_special_tokens=True)
                verdicts.append(all(score(x, text)["strict"]))
    return verdicts


def paired(a: list[float], b: list[float]) -> tuple[float, float]:
    d = [y - x for x, y in zip(a, b)]
    m = statistics.fmean(d)
    return m, statistics.stdev(d) / math.sqrt(len(d)) if len(d) > 1 else float("nan")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="smollm2-135m-instruct")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--texts", type=int, default=40)
    p.add_argument("--ifeval", type=int, default=0, help="held-out IFEval-kind prompts to score (0: none)")
    p.add_argument("--recipe", default=str(ROOT / "recipes/bench_llm/ifeval_quick.yaml"),
                   help="the ifeval_bench recipe whose held-out prompts --ifeval scores")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json")
    args = p.parse_args(argv)

    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer

    from llm.shipped import provenance, resolve
    from mpo.provenance import git_commit

    torch.set_num_threads(args.threads)
    folder = resolve(args.model)
    tok = AutoTokenizer.from_pretrained(folder)
    paragraphs = texts(args.texts)
    held = []
    if args.ifeval:
        from bench_llm.ifeval_build import make_prompts
        from bench_llm.ifeval_recipe import load_recipe

        held = make_prompts(load_recipe(args.recipe))["held_out"][:args.ifeval]

    def fresh():
        return AutoModelForCausalLM.from_pretrained(folder, dtype=torch.float32).eval()

    t0 = time.perf_counter()
    base = fresh()
    base_nll = nll_per_token(base, tok, paragraphs)
    base_if = ifeval_strict(base, tok, held) if held else []
    res = {"machine": f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
                      f"{torch.get_num_threads()} threads",
           "model": provenance(args.model) or args.model, "texts": len(paragraphs), "commit": git_commit(),
           "nll_per_token": statistics.fmean(base_nll), "ifeval_prompts": len(held),
           "ifeval_recipe": args.recipe if held else None,
           "ifeval_prompt_strict": 100 * statistics.fmean(base_if) if held else None, "draws": []}
    for s in range(args.seeds):
        m = fresh()
        perturb(m, seed=s)
        dn, dn_se = paired(base_nll, nll_per_token(m, tok, paragraphs))
        draw = {"seed": s, "nll_change": dn, "nll_change_se": dn_se}
        if held:
            v = ifeval_strict(m, tok, held)
            da, da_se = paired([100.0 * x for x in base_if], [100.0 * x for x in v])
            draw.update(ifeval_change=da, ifeval_change_se=da_se)
        res["draws"].append(draw)
        print(json.dumps(draw), flush=True)
    res["seconds"] = round(time.perf_counter() - t0, 1)
    print(f"{res['machine']}; {len(paragraphs)} paragraphs of docs/: {res['nll_per_token']:.4f} nats/token")
    for d in res["draws"]:
        line = f"  draw {d['seed']}: nll {d['nll_change']:+.4f} ± {d['nll_change_se']:.4f} nats/token"
        if held:
            line += f"; IFEval prompt strict {d['ifeval_change']:+.1f} ± {d['ifeval_change_se']:.1f} points"
        print(line)
    if held:
        print(f"  start: IFEval prompt strict {res['ifeval_prompt_strict']:.1f} on {len(held)} prompts")
    print(f"{res['seconds']:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
