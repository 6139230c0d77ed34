"""Verifiable-instruction bench recipes (``kind: ifeval_bench``): the schema and its checks, without torch.

One recipe is one experiment on a real model: the start model (a shipped name, a Hub id or a folder),
the generated prompts (``bench_llm.ifeval_task``), the on-policy preference data (samples of the start
model scored by IFEval's checkers), the settings, the grid of objectives (LLM recipes, ``kind: llm``,
trained exactly as ``mpo train`` trains them) over settings and seeds, and the evaluation. ``mpo
bench-llm`` runs it (docs/bench_llm.md lists every key).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal, Mapping

from mpo.errors import ConfigError
from mpo.recipe import build, check_folder_name, default_name, fail, load

from .recipe import GridObjectiveSpec, check_judge, check_settings, resolve_rows


@dataclass
class PromptsSpec:
    train: int = 300             # training prompts (each gives at most one preference pair)
    held_out: int = 150          # held-out prompts: other requests, and some constraint pairs never trained on
    pair_share: float = 0.5      # the share of prompts with two constraints (the rest have one)
    seed: int | None = None      # default: the recipe's seed

    def __post_init__(self):
        if self.train < 2 or self.held_out < 2:
            raise ConfigError(f"train, held_out: expected at least 2 prompts each, got {self.train}, {self.held_out}")
        if not 0.0 <= self.pair_share <= 1.0:
            raise ConfigError(f"pair_share: expected a number in [0, 1], got {self.pair_share}")


@dataclass
class SamplingSpec:
    """The start model's own samples, from which the pairs are drawn (on-policy)."""

    samples: int = 4             # per training prompt
    temperature: float = 0.8
    max_new_tokens: int = 96
    batch_size: int = 16
    cache_dir: str = "runs/bench_llm_cache/ifeval"

    def __post_init__(self):
        if self.samples < 2:
            raise ConfigError(f"samples: expected at least 2 per prompt (a pair needs two), got {self.samples}")
        if not self.temperature > 0:
            raise ConfigError(f"temperature: expected a number > 0, got {self.temperature}")
        if self.max_new_tokens < 1 or self.batch_size < 1:
            raise ConfigError("max_new_tokens, batch_size: expected positive integers")


@dataclass
class IFSettingSpec:
    """``base``: chosen = a best-scored sample, rejected = a worst-scored one, prompts whose samples all
    score the same dropped (counted); ``noisy``: base with a share ``flip`` of the pairs swapped;
    ``length``: a judge biased to length: ties go to the longer sample, and a prompt whose samples all
    score the same gives the longest against the shortest instead of being dropped; ``corrected``: base,
    except that a prompt where no sample follows every constraint gets the best sample corrected by rule
    (``ifeval_correct``: kept only if the checkers then accept it) against that sample as it was.
    ``flip`` on ``length`` or ``corrected`` swaps that share of their pairs too (noisy labels on data
    whose labels carry information); ``noisy`` is ``base`` with ``flip``, and needs it."""

    name: str
    kind: Literal["base", "noisy", "length", "corrected"] = "base"
    flip: float | None = None

    def __post_init__(self):
        if self.kind == "noisy" and self.flip is None:
            raise ConfigError(f"flip: a noisy setting needs flip in (0, 1); {self.name!r} has none")
        if self.kind == "base" and self.flip is not None:
            raise ConfigError(f"flip: base with flipped labels is kind noisy; write kind: noisy in {self.name!r}")
        if self.flip is not None and not 0.0 < self.flip < 1.0:
            raise ConfigError(f"flip: expected a share in (0, 1), got {self.flip} in {self.name!r}")


@dataclass
class IFEvaluationSpec:
    max_new_tokens: int = 96     # greedy, on the held-out prompts
    batch_size: int = 16
    judge: str = "ifeval"        # an AlpacaEval judge; the shipped one scores with IFEval's checkers

    def __post_init__(self):
        if self.max_new_tokens < 1 or self.batch_size < 1:
            raise ConfigError("max_new_tokens, batch_size: expected positive integers")


@dataclass(kw_only=True)
class IFEvalBenchRecipe:
    kind: Literal["ifeval_bench"]
    name: str | None = None
    description: str | None = None
    model: str = "smollm2-135m-instruct"   # the start model: a shipped name (llm/shipped.py), Hub id or folder
    prompts: PromptsSpec = field(default_factory=PromptsSpec)
    sampling: SamplingSpec = field(default_factory=SamplingSpec)
    settings: list[IFSettingSpec] = field(default_factory=lambda: [IFSettingSpec("base")])
    objectives: list[GridObjectiveSpec]
    seeds: int = 2
    evaluation: IFEvaluationSpec = field(default_factory=IFEvaluationSpec)
    output_dir: str | None = None
    seed: int = 0

    @property
    def prompt_seed(self) -> int:
        return self.seed if self.prompts.seed is None else self.prompts.seed


def load_recipe(path, overrides: list[str] = ()) -> IFEvalBenchRecipe:
    return load(path, overrides, kind="ifeval_bench")


def recipe_from_dict(data: Mapping, source: str = "recipe") -> IFEvalBenchRecipe:
    """The validated recipe; every LLM recipe it names is loaded with its overrides and validated too."""
    from llm.checks import check_model_source
    from llm.recipe import load_recipe as load_llm
    from mpo.errors import MPOError

    r = build(IFEvalBenchRecipe, data, source)
    if r.name is not None:
        check_folder_name(r.name, source, "name")
    if r.seeds < 1:
        raise fail(source, "seeds", f"expected a positive integer, got {r.seeds}")
    if r.seed < 0 or (r.prompts.seed is not None and r.prompts.seed < 0):
        raise fail(source, "seed", "expected an integer >= 0")
    try:
        check_model_source(r.model, "model")
    except MPOError as e:
        raise fail(source, "model", str(e).removeprefix("model: ")) from None
    if not r.objectives:
        raise fail(source, "objectives", "expected at least one {recipe: ...} row")
    check_settings(r.settings, source)
    check_judge(r.evaluation.judge, [], source)
    rows = resolve_rows(r.objectives, source,
                        lambda row: load_llm(row.recipe, [*row.overrides, f"model.name_or_path={r.model}"]))
    for i, llm in enumerate(rows):
        if llm.peft is None:
            raise fail(source, f"objectives.{i}.recipe", "the bench trains LoRA adapters on the start model; set peft")
    return r


def sft_row(r: IFEvalBenchRecipe) -> str | None:
    """The label of the first row that trains SFT on the chosen answers alone (every stage ``kind: sft``):
    the row the tables compare every preference objective with (goal (c)); None if the grid has none."""
    from llm.recipe import load_recipe as load_llm

    for row in r.objectives:
        llm = load_llm(row.recipe, [*row.overrides, f"model.name_or_path={r.model}"])
        if all(stage.kind == "sft" for stage in llm.stages):
            return row.label
    return None


def resolved(r: IFEvalBenchRecipe, source: str | None = None) -> IFEvalBenchRecipe:
    name = default_name(r.name, source, "ifeval_bench")
    return dataclasses.replace(r, name=name, output_dir=r.output_dir or f"runs/bench_llm/{name}")
