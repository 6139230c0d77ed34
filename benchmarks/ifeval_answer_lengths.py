"""How long the verifiable-instruction bench's answers are, and how many run to the generation budget.

An answer cut at ``evaluation.max_new_tokens`` fails every constraint that needs its end (a postscript,
an end phrase, word and sentence limits), so the share of answers at the budget says how much of a
row's accuracy is length rather than instruction following. For the start model and every cell of
each run: the mean new tokens per answer as ``eval generate`` recorded it (exact), and the answers at
the budget, counted by encoding each output again with the model's tokenizer (an answer within
``--slack`` tokens of the budget counts: re-encoding text can merge or split a token at the end).

``--start-budget N`` also has the start model answer the run's held-out prompts again at N new tokens
(greedy, as the bench does; into ``<run>/start-budget-N/``, resumable) and scores them with the same
checkers, paired by prompt with the run's start row: how many of the start model's failures are the
budget's.

    python benchmarks/ifeval_answer_lengths.py runs/bench_llm/ifeval_quick_random
    python benchmarks/ifeval_answer_lengths.py runs/bench_llm/ifeval_quick_random --start-budget 192
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def lengths(outputs: list[str], encode, budget: int, slack: int = 2) -> dict:
    """``encode``: text -> token ids. The answers' mean length in tokens and how many reach the budget."""
    n = [len(encode(o)) for o in outputs]
    return {"answers": len(n), "mean_tokens": sum(n) / len(n), "at_budget": sum(k >= budget - slack for k in n)}


def answer_files(run: Path) -> list[tuple[str, Path]]:
    """(label, generation folder) for the start model and every finished cell, in the run's order."""
    found = [("start model", run / "reference")]
    found += [(str(c.relative_to(run / "cells")), c / "eval") for c in sorted((run / "cells").glob("*/*/seed-*"))
              if (c / "eval" / "model_outputs.json").is_file()]
    return found


def start_at_budget(run: Path, r, budget: int, encode, slack: int) -> str:
    """The start model's greedy answers to the run's held-out prompts at ``budget`` new tokens, scored and
    compared with the run's start row (paired by prompt); a markdown paragraph. ``encode``: text -> ids."""
    from bench_llm.build import outputs
    from bench_llm.ifeval_run import paired_difference, score_outputs
    from eval.generate import GenerationSettings
    from llm.shipped import resolve
    from mpo.statistics import mean_se

    held = json.loads((run / "prompts.json").read_text())
    start = json.loads((run / "reference" / "ifeval.json").read_text())
    settings = GenerationSettings(max_new_tokens=budget, batch_size=r.evaluation.batch_size)
    out = outputs(Path(resolve(r.model)), [x["prompt"] for x in held], run / f"start-budget-{budget}", settings,
                  f"start-budget-{budget}")
    doc = score_outputs(out, held)
    got = lengths([o["output"] for o in json.loads(out.read_text())], encode, budget, slack)
    m, se = mean_se(paired_difference([doc], [start]))
    acc = doc["accuracies"]["prompt_level_strict"]
    return (f"The start model at {budget} new tokens: prompt-level strict {acc['accuracy']:.1f} ± "
            f"{acc['standard_error']:.1f} ({m:+.1f} ± {se:.1f} against its row at {r.evaluation.max_new_tokens}, paired by "
            f"prompt), instruction-level strict {doc['accuracies']['instruction_level_strict']['accuracy']:.1f}; "
            f"{got['at_budget']} of {got['answers']} answers at the new budget, {got['mean_tokens']:.1f} tokens on average "
            f"(re-encoded).\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="ifeval_bench run folders")
    ap.add_argument("--slack", type=int, default=2, help="tokens below the budget that still count as at it")
    ap.add_argument("--start-budget", type=int, metavar="N",
                    help="also the start model's held-out answers at N new tokens, scored and paired with its row")
    args = ap.parse_args(argv)
    if args.slack < 0:
        ap.error(f"--slack: a number of tokens, 0 or more (got {args.slack})")
    if args.start_budget is not None and args.start_budget < 1:
        ap.error(f"--start-budget: new tokens, 1 or more (got {args.start_budget})")

    from transformers import AutoTokenizer

    from bench_llm.ifeval_recipe import load_recipe
    from llm.shipped import resolve

    for run in map(Path, args.runs):
        if not (run / "resolved_recipe.yaml").is_file():
            ap.exit(2, f"{run}: not an ifeval_bench run folder (no resolved_recipe.yaml)\n")
        r = load_recipe(run / "resolved_recipe.yaml")
        tokenizer = AutoTokenizer.from_pretrained(resolve(r.model))
        encode = lambda t: tokenizer.encode(t, add_special_tokens=False)  # noqa: E731  (the answer's tokens only)
        budget = r.evaluation.max_new_tokens
        print(f"{run}: budget {budget} new tokens\n\n| answers of | mean new tokens (recorded) | at the budget (re-encoded) |"
              "\n| --- | --- | --- |")
        for label, folder in answer_files(run):
            outs = [o["output"] for o in json.loads((folder / "model_outputs.json").read_text())]
            gen = json.loads((folder / "generation.json").read_text())
            got = lengths(outs, encode, budget, args.slack)
            made = gen.get("generated_now") or gen["n"]  # a resumed generation counts the tokens it made now
            note = "" if made == gen["n"] else f" (the {made} generated last)"
            print(f"| {label} | {gen['new_tokens'] / made:.1f}{note} | {got['at_budget']} of {got['answers']} |")
        print()
        if args.start_budget:
            print(start_at_budget(run, r, args.start_budget, encode, args.slack))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
