"""``mpo bench-llm RECIPE [key.sub=value ...] [--dry-run]``: the LLM bench (``kind: llm_bench`` recipes,
docs/bench_llm.md). Light at import time; torch, transformers and alpaca_eval load inside the command."""

from __future__ import annotations

from mpo.cli_args import add_recipe_arguments, recipe_command

cmd_bench_llm = recipe_command("bench_llm.recipe:load_recipe", "bench_llm.recipe:resolved", "bench_llm.run:run",
                               "table.md, true_reward.png, cells/")


def register(sub) -> None:
    s = sub.add_parser("bench-llm", help="the LLM bench: a synthetic task with a computable judge, trained and "
                                         "judged end to end on a CPU",
                       description="mpo bench-llm RECIPE builds a small model and two generators of a synthetic "
                                   "instruction task (cached), preference datasets of known quality, trains every "
                                   "objective of the recipe on every setting and seed with mpo train, generates, "
                                   "judges with AlpacaEval and tabulates (docs/bench_llm.md).")
    add_recipe_arguments(s, "an LLM bench (kind: llm_bench)", "seeds=1, dataset.rows=128")
    s.set_defaults(fn=cmd_bench_llm)
