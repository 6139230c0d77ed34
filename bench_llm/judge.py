"""The synthetic task's judge, as AlpacaEval runs it: a Bradley-Terry judge on the judged reward.

``eval/judges/synthetic_task/configs.yaml`` names these two functions, so ``mpo eval alpaca --judge
synthetic_task`` goes through ``alpaca_eval.evaluate`` exactly as the Llama-3.1-70B judge does:

- ``completions`` is the annotator's ``fn_completions``. AlpacaEval fills the prompt template
  (``prompt.txt``: the instruction and the two outputs between markers) and hands over the prompts;
  for each, this returns the log-probabilities of the answer tokens ``m`` (output 1 is better) and ``M``
  in the layout of OpenAI's ``logprobs``, with ``P(m) = sigmoid((R_1 - R_2) / temperature)`` where
  ``R = task.judged_reward`` (correctness plus the known verbosity bias). AlpacaEval's
  ``logprob_parser`` turns that into the preference ``2 - P(m)``, so the win rate is the judge's expected
  win rate, as with AlpacaEval 2's weighted judges. AlpacaEval randomises the order of the outputs and
  undoes it afterwards, as for any judge.
- ``true_reward`` scores a model's outputs without the bias (``task.correctness``): mean, standard error
  over instructions, per kind, and the mean verbosity. ``mpo eval alpaca`` puts it in the summary
  (``true_reward``) and ``mpo eval report`` shows it beside the win rate.
"""

from __future__ import annotations

import math
import re
import time
from typing import Sequence

from mpo.errors import ConfigError, InputError

from . import task

_PROMPT = re.compile(r"<<instruction>>\n(.*)\n<<output_1>>\n(.*)\n<<output_2>>\n(.*)\n<<end>>", re.DOTALL)


def parse_prompt(prompt: str) -> tuple[str, str, str]:
    """(instruction, output_1, output_2) of a prompt filled from ``prompt.txt``."""
    m = _PROMPT.search(prompt)
    if m is None:
        raise InputError("synthetic_task judge: a prompt does not have the <<instruction>>/<<output_1>>/<<output_2>>/"
                         "<<end>> layout of eval/judges/synthetic_task/prompt.txt; keep that prompt_template")
    return m.group(1), m.group(2), m.group(3)


def preference_logit(instruction: str, first: str, second: str, length_bias: float, temperature: float) -> float:
    """log P(first is better) - log P(second is better) under the Bradley-Terry judge: the reward
    difference over the temperature; +-inf at temperature 0 (always the higher reward), 0 on a tie."""
    diff = task.judged_reward(instruction, first, length_bias) - task.judged_reward(instruction, second, length_bias)
    if diff == 0:
        return 0.0
    return diff / temperature if temperature > 0 else math.copysign(math.inf, diff)


def log_sigmoid(z: float) -> float:
    """log(1 / (1 + e^-z)), exact for any z (no overflow for a small temperature's huge logits)."""
    return -math.log1p(math.exp(-z)) if z >= 0 else z - math.log1p(math.exp(z))


def preference_probability(instruction: str, first: str, second: str, length_bias: float, temperature: float) -> float:
    """P(first is better) under the Bradley-Terry judge; temperature 0 always prefers the higher reward."""
    z = preference_logit(instruction, first, second, length_bias, temperature)
    return 1.0 / (1.0 + math.exp(-z)) if z > -700.0 else math.exp(z)  # below -700, e^-z would overflow


def _logprob(logp: float) -> float:
    return max(logp, -1e4)  # a finite floor: the parser takes exp() of it


def completions(prompts: Sequence[str], length_bias: float = 0.3, temperature: float = 0.1) -> dict:
    """AlpacaEval ``fn_completions``: the Bradley-Terry judge's answer-token log-probabilities per prompt."""
    if not temperature >= 0 or not math.isfinite(length_bias):
        raise ConfigError(f"synthetic_task judge: completions_kwargs.temperature must be >= 0 (got {temperature}) and "
                          f"length_bias finite (got {length_bias})")
    start = time.perf_counter()
    results = []
    for prompt in prompts:
        instruction, out1, out2 = parse_prompt(prompt)
        try:
            z = preference_logit(instruction, out1, out2, length_bias, temperature)
        except ValueError as e:
            raise InputError(f"synthetic_task judge: {e}; this judge scores only the synthetic task's instructions "
                             f"(bench_llm.task)") from None
        top = [{"token": "m", "logprob": _logprob(log_sigmoid(z))}, {"token": "M", "logprob": _logprob(log_sigmoid(-z))}]
        best = top[0] if z >= 0 else top[1]
        results.append({"text": best["token"], "logprobs": {"content": [{**best, "top_logprobs": top}]}})
    per = (time.perf_counter() - start) / max(len(prompts), 1)
    return dict(completions=[r["text"] for r in results], completions_all=results,
                price_per_example=[0.0] * len(results), time_per_example=[per] * len(results))


def true_reward(rows: Sequence[dict]) -> dict:
    """The true reward (correctness, no bias) of outputs ``[{instruction, output}, ...]``."""
    scores = [task.correctness(r["instruction"], r["output"]) for r in rows]
    n = len(scores)
    mean = sum(scores) / n
    se = math.sqrt(sum((s - mean) ** 2 for s in scores) / (n - 1) / n) if n > 1 else None
    by_kind: dict[str, list[float]] = {}
    for r, s in zip(rows, scores):
        by_kind.setdefault(r["instruction"].split()[0], []).append(s)
    return {"mean": mean, "standard_error": se, "n": n,
            "by_kind": {k: sum(v) / len(v) for k, v in sorted(by_kind.items())},
            "verbosity": sum(task.verbosity(r["output"]) for r in rows) / n,
            "definition": "bench_llm.task.correctness: 1 right, partial credit for near misses, no verbosity bias"}
