"""The IFEval-kind task's judge, as AlpacaEval runs it (``eval/judges/ifeval/configs.yaml``).

- ``completions`` is the annotator's ``fn_completions``: for each filled prompt (the instruction and
  two outputs between markers, as ``eval/judges/synthetic_task/prompt.txt`` lays them out) both outputs
  are scored by lm-eval's IFEval checkers (``ifeval_checkers.score``) on the instruction's constraints;
  the one with the higher ``rank`` wins (log-probability 0 on its token), equal ranks are a draw (log
  0.5 on both). AlpacaEval's ``logprob_parser`` turns that into its preference (1, 1.5 or 2).
- ``true_reward`` gives IFEval's four accuracies of a model's outputs (``ifeval_checkers.accuracies``);
  its ``mean`` and ``standard_error`` are prompt-level strict accuracy as a fraction, which ``mpo eval
  report`` shows beside the win rate.

Both read the prompt records (``prompts_file``: a JSON file of ``{prompt, instruction_id_list, kwargs}``)
and find an instruction's constraints by its text.
"""

from __future__ import annotations

import functools
import json
import math
import time
from pathlib import Path
from typing import Sequence

from mpo.errors import ConfigError, InputError

from .ifeval_checkers import accuracies, score
from .judge import parse_prompt


@functools.lru_cache(maxsize=8)
def _records(path: str, mtime_ns: int) -> dict[str, dict]:
    rows = json.loads(Path(path).read_text(encoding="utf-8"))
    return {r["prompt"]: r for r in rows}


def records(prompts) -> dict[str, dict]:
    """prompt text -> its record, from the JSON file ``prompts``."""
    if not prompts:
        raise ConfigError("ifeval judge: completions_kwargs.prompts_file is not set; give the JSON file of prompt records "
                          "(--judge-set completions_kwargs.prompts_file=FILE; mpo bench-llm sets it)")
    p = Path(prompts)
    if not p.is_file():
        raise ConfigError(f"ifeval judge: completions_kwargs.prompts_file: {prompts}: no such file")
    return _records(str(p.resolve()), p.stat().st_mtime_ns)


def lookup(table: dict[str, dict], instruction: str) -> dict:
    rec = table.get(instruction)
    if rec is None:
        raise InputError(f"ifeval judge: the instruction {instruction[:80]!r} is not in the prompts file; this judge "
                         f"scores only the prompts it was given (completions_kwargs.prompts_file)")
    return rec


def rank(result: dict) -> tuple:
    """How well one response follows its constraints, compared lexicographically: all followed
    (strict), the share followed (strict), the share followed (loose)."""
    s, lo = result["strict"], result["loose"]
    return (all(s), sum(s) / len(s), sum(lo) / len(lo))


def completions(prompts: Sequence[str], prompts_file: str | None = None) -> dict:
    """AlpacaEval ``fn_completions``: per filled prompt, the answer-token log-probabilities of the output
    that follows more of the instruction's constraints (a draw when both follow as many)."""
    table = records(prompts_file)
    start = time.perf_counter()
    results = []
    for prompt in prompts:
        instruction, out1, out2 = parse_prompt(prompt)
        rec = lookup(table, instruction)
        r1, r2 = rank(score(rec, out1)), rank(score(rec, out2))
        lp1, lp2 = (0.0, -1e4) if r1 > r2 else (-1e4, 0.0) if r2 > r1 else (math.log(0.5), math.log(0.5))
        top = [{"token": "m", "logprob": lp1}, {"token": "M", "logprob": lp2}]
        best = top[0] if lp1 >= lp2 else top[1]
        results.append({"text": best["token"], "logprobs": {"content": [{**best, "top_logprobs": top}]}})
    per = (time.perf_counter() - start) / max(len(prompts), 1)
    return dict(completions=[r["text"] for r in results], completions_all=results,
                price_per_example=[0.0] * len(results), time_per_example=[per] * len(results))


def true_reward(rows: Sequence[dict], prompts_file: str | None = None) -> dict:
    """IFEval's four accuracies of outputs ``[{instruction, output}, ...]``; ``mean``: prompt-level strict
    accuracy as a fraction (with its standard error), for ``mpo eval report``."""
    table = records(prompts_file)
    scored = [score(lookup(table, r["instruction"]), r["output"]) for r in rows]
    acc = accuracies(scored)
    pls = acc["prompt_level_strict"]
    return {"mean": pls["accuracy"] / 100, "standard_error": None if pls["standard_error"] is None
            else pls["standard_error"] / 100, "n": len(rows), "ifeval": acc,
            "definition": "IFEval prompt-level strict accuracy (lm-eval's checkers), as a fraction"}
