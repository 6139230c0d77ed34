"""``mpo bench-llm RECIPE [key.sub=value ...] [--dry-run] [--workers N] [--only ROW ...]``: the LLM benches (docs/bench_llm.md):
``kind: llm_bench`` (the synthetic task on a scratch model) and ``kind: ifeval_bench`` (a real
instruct model on verifiable instructions). Light at import time; torch, transformers and
alpaca_eval load inside the command."""

from __future__ import annotations

from mpo.cli_args import add_recipe_arguments, positive_int, recipe_command

KINDS = ("llm_bench", "ifeval_bench")


def load_recipe(path, overrides=()):
    from mpo.recipe import load

    return load(path, list(overrides), kind=KINDS)


def resolved(recipe, source=None):
    if recipe.kind == "ifeval_bench":
        from .ifeval_recipe import resolved as resolve
    else:
        from .recipe import resolved as resolve
    return resolve(recipe, source)


def run(recipe, source=None, workers: int = 1, only=()):
    if recipe.kind == "ifeval_bench":
        from .ifeval_run import run as run_bench

        return run_bench(recipe, source=source, workers=workers, only=tuple(only))
    if workers != 1 or only:
        from mpo.errors import ConfigError

        flag = "--workers" if workers != 1 else "--only"
        raise ConfigError(f"{source or recipe.name}: {flag}: kind llm_bench runs its whole grid in one process, in "
                          f"minutes; drop {flag}")
    from .run import run as run_bench

    return run_bench(recipe, source=source)


def cmd_bench_llm(args) -> int:
    return recipe_command("bench_llm.cli:load_recipe", "bench_llm.cli:resolved",
                          lambda recipe, source: run(recipe, source, workers=args.workers, only=args.only or ()),
                          "table.md, cells/; ifeval_bench also ifeval.md")(args)


def register(sub) -> None:
    s = sub.add_parser("bench-llm", help="the LLM benches: a synthetic task on a scratch model, or a real instruct "
                                         "model on verifiable instructions, trained and judged end to end on a CPU",
                       description="mpo bench-llm RECIPE trains every objective of the recipe on every setting and "
                                   "seed with mpo train, generates, judges with AlpacaEval and tabulates "
                                   "(docs/bench_llm.md). kind: llm_bench builds a small model and two generators of "
                                   "a synthetic task; kind: ifeval_bench aligns a real model (SmolLM2-135M-Instruct, "
                                   "shipped by a PyPI package) on its own samples scored by IFEval's checkers.")
    add_recipe_arguments(s, "an LLM bench (kind: llm_bench or ifeval_bench)", "seeds=1, prompts.train=64")
    s.add_argument("--workers", type=positive_int, default=1, metavar="N",
                   help="kind ifeval_bench: train and judge N cells at once, each in its own process with the cores "
                        "shared out (on 2 cores, 2 workers do about 1.26x the work of 1); resuming with another N is fine")
    s.add_argument("--only", action="append", metavar="ROW", default=None,
                   help="kind ifeval_bench: train only this row's cells now (a row label, or 'row / setting'; repeat "
                        "for more); the run stays unfinished until a run without --only does the rest")
    s.set_defaults(fn=cmd_bench_llm)
