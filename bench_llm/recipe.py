"""LLM bench recipes (``kind: llm_bench``): the schema and its checks, without torch.

One recipe is one whole experiment: the synthetic task and its judge, the base model's shape, the
two generators (trained from scratch by ``mpo train``), the preference datasets, the grid of
objectives (LLM recipes, ``kind: llm``, trained exactly as ``mpo train`` trains them) over settings and
seeds, and the evaluation. docs/bench_llm.md lists every key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal, Mapping

from mpo.errors import ConfigError
from mpo.recipe import build, check_folder_name, check_label_folders, default_name, fail, find_path, label_folder, load

from .model import ModelShape
from .task import KINDS


@dataclass
class TaskSpec:
    kinds: list[str] = field(default_factory=lambda: list(KINDS))
    length_bias: float = 0.3        # the judges' verbosity bias (task.judged_reward)
    judge_temperature: float = 0.1  # Bradley-Terry temperature in reward units; 0: always the higher reward

    def __post_init__(self):
        if not self.kinds:
            raise ConfigError("kinds: expected at least one of " + ", ".join(KINDS))
        for k in self.kinds:
            if k not in KINDS:
                raise ConfigError(f"kinds: {k!r} is not a kind of the task; kinds are {', '.join(KINDS)}")
        if len(set(self.kinds)) != len(self.kinds):
            raise ConfigError(f"kinds: each kind once, got {self.kinds}")
        if not self.judge_temperature >= 0:
            raise ConfigError(f"judge_temperature: expected a number >= 0, got {self.judge_temperature}")


@dataclass
class DemonstrationSpec:
    """How a generator's training answers are written (task.demonstration)."""

    error_rate: float = 0.0    # probability of the kind's systematic error
    verbose_rate: float = 0.0  # probability of a verbose preamble

    def __post_init__(self):
        for k in ("error_rate", "verbose_rate"):
            if not 0.0 <= getattr(self, k) <= 1.0:
                raise ConfigError(f"{k}: expected a probability in [0, 1], got {getattr(self, k)}")


@dataclass
class GeneratorsSpec:
    """The good and the bad generator, each trained from the base model by the recipe ``recipe``
    (``kind: llm``, full fine-tuning) on ``rows`` demonstrations. The bad one is where every preference
    run starts, as the bench's agents start from the original agent."""

    recipe: str = "../llm/synthetic/generator.yaml"
    rows: int = 6000
    good: DemonstrationSpec = field(default_factory=DemonstrationSpec)
    bad: DemonstrationSpec = field(default_factory=lambda: DemonstrationSpec(error_rate=0.6, verbose_rate=0.5))
    overrides: list[str] = field(default_factory=list)  # applied to the generator recipe (epochs, learning rate)

    def __post_init__(self):
        if self.rows < 8:
            raise ConfigError(f"rows: expected at least 8, got {self.rows}")


@dataclass
class DatasetSpec:
    rows: int = 512              # preference pairs per setting
    temperature: float = 1.0     # sampling temperature of the generators
    max_new_tokens: int = 32
    cache_dir: str = "runs/bench_llm_cache"
    seed: int | None = None      # default: the recipe's seed

    def __post_init__(self):
        if self.rows < 4:
            raise ConfigError(f"rows: expected at least 4, got {self.rows}")
        if not self.temperature > 0:
            raise ConfigError(f"temperature: expected a number > 0, got {self.temperature}")
        if self.max_new_tokens < 1:
            raise ConfigError(f"max_new_tokens: expected a positive integer, got {self.max_new_tokens}")


@dataclass
class SettingSpec:
    name: str
    kind: Literal["base", "noisy", "mixed"] = "base"
    flip: float | None = None

    def __post_init__(self):
        if self.kind == "noisy" and (self.flip is None or not 0.0 < self.flip < 1.0):
            raise ConfigError(f"flip: a noisy setting needs flip in (0, 1), got {self.flip}")
        if self.kind != "noisy" and self.flip is not None:
            raise ConfigError(f"flip: only a noisy setting flips labels; remove flip from {self.name!r}")


@dataclass
class GridObjectiveSpec:
    """A row of the table: an LLM recipe (``kind: llm``) and overrides on it."""

    recipe: str
    label: str | None = None           # the row's name; default: the objective as mpo eval report shows it
    overrides: list[str] = field(default_factory=list)


@dataclass
class EvaluationSpec:
    instructions: int = 200            # held out: none is a prompt of the preference data
    max_new_tokens: int = 32
    batch_size: int = 200
    judge: str = "synthetic_task"      # an AlpacaEval judge (eval/judges), with the task's bias and temperature


@dataclass(kw_only=True)
class LLMBenchRecipe:
    kind: Literal["llm_bench"]
    name: str | None = None
    description: str | None = None
    task: TaskSpec = field(default_factory=TaskSpec)
    model: ModelShape = field(default_factory=ModelShape)
    generators: GeneratorsSpec = field(default_factory=GeneratorsSpec)
    dataset: DatasetSpec = field(default_factory=DatasetSpec)
    settings: list[SettingSpec] = field(default_factory=lambda: [SettingSpec("base")])
    objectives: list[GridObjectiveSpec]
    seeds: int = 3
    evaluation: EvaluationSpec = field(default_factory=EvaluationSpec)
    output_dir: str | None = None
    seed: int = 0

    @property
    def data_seed(self) -> int:
        return self.seed if self.dataset.seed is None else self.dataset.seed


def load_recipe(path, overrides: list[str] = ()) -> LLMBenchRecipe:
    return load(path, overrides, kind="llm_bench")


def _recipe_path(p: str, source: str, where: str) -> str:
    found = find_path(p, source)
    if found is None or not found.is_file():
        raise fail(source, where, f"no such recipe file {p!r} (paths are relative to the current folder or the "
                                  f"recipe's folder)")
    return str(found)


def recipe_from_dict(data: Mapping, source: str = "recipe") -> LLMBenchRecipe:
    """The validated recipe; every LLM recipe it names is loaded with its overrides and validated too."""
    from llm.recipe import load_recipe as load_llm

    r = build(LLMBenchRecipe, data, source)
    if r.name is not None:
        check_folder_name(r.name, source, "name")
    if r.seeds < 1:
        raise fail(source, "seeds", f"expected a positive integer, got {r.seeds}")
    if not r.objectives:
        raise fail(source, "objectives", "expected at least one {recipe: ...} row")
    check_settings(r.settings, source)
    if r.evaluation.instructions < 2 or r.evaluation.batch_size < 1 or r.evaluation.max_new_tokens < 1:
        raise fail(source, "evaluation", "instructions >= 2, batch_size >= 1 and max_new_tokens >= 1")
    r.generators.recipe = _recipe_path(r.generators.recipe, source, "generators.recipe")
    gen = load_llm(r.generators.recipe, r.generators.overrides)
    if gen.peft is not None or [s.kind for s in gen.stages] != ["sft"]:
        raise fail(source, "generators.recipe", "a generator is trained from scratch: one sft stage and peft: null")
    check_judge(r.evaluation.judge, judge_overrides(r), source)
    resolve_rows(r.objectives, source, lambda row: load_llm(row.recipe, row.overrides))
    return r


def check_settings(settings, source: str) -> None:
    """Every setting's name is a folder name (it names the cells' folders), and no two are alike."""
    names = [s.name for s in settings]
    for i, s in enumerate(settings):
        check_folder_name(s.name, source, f"settings.{i}.name")
        if names.index(s.name) != i:
            raise fail(source, f"settings.{i}.name", f"setting {s.name!r} is named twice")


def resolve_rows(rows: list[GridObjectiveSpec], source: str, load_row) -> list:
    """Each row's recipe file found and loaded with ``load_row(row)`` (a row that would not train fails here,
    naming its file), its label set (default: the objective as the reports show it), and no two labels
    alike or naming the same cell folder (``bench_llm.run.cell_dir``). Returns the loaded LLM recipes."""
    labels, loaded = [], []
    for i, row in enumerate(rows):
        row.recipe = _recipe_path(row.recipe, source, f"objectives.{i}.recipe")
        llm = load_row(row)
        label = row.label or row_label(llm)
        if label in labels:
            raise fail(source, f"objectives.{i}", f"two rows are labelled {label!r}; set label: on one of them")
        labels.append(label)
        row.label = label
        loaded.append(llm)
    check_label_folders(labels, source, lambda i: f"objectives.{i}.label", lambda x: label_folder(x).lower())
    return loaded


def judge_overrides(r: LLMBenchRecipe) -> list[str]:
    """The judge's settings that come from the task: its verbosity bias and Bradley-Terry temperature."""
    return [f"completions_kwargs.length_bias={r.task.length_bias}",
            f"completions_kwargs.temperature={r.task.judge_temperature}"]


def check_judge(judge: str, overrides: list[str], source: str) -> None:
    """``evaluation.judge`` found and its config read now (with the bench's settings), not after the
    models and reference outputs are built; errors name the recipe's key, not a command-line option."""
    from eval.judges import load_judge
    from mpo.errors import MPOError

    where = f"{source}: evaluation.judge:"
    try:
        load_judge(judge, overrides=overrides, option=where)
    except MPOError as e:
        if str(e).startswith(where):
            raise ConfigError(str(e)) from None
        raise fail(source, "evaluation.judge", str(e)) from None


def row_label(llm) -> str:
    """A row's name as ``mpo eval report`` shows a run's objective (TA-MPO with its schedule number)."""
    from eval.report import display_objective

    from pathlib import Path

    last = llm.stages[-1]
    spec = last.objective or (llm.objective if last.kind == "po" else None)
    if spec is not None and spec.file:
        return Path(spec.file).stem
    obj = llm.stage_objective(len(llm.stages) - 1)
    sched = obj.params.get("schedule") if obj.name == "ta_mpo" else None
    return display_objective(obj.name, getattr(sched, "name", sched))


def resolved(r: LLMBenchRecipe, source: str | None = None) -> LLMBenchRecipe:
    name = default_name(r.name, source, "bench_llm")
    return dataclasses.replace(r, name=name, output_dir=r.output_dir or f"runs/bench_llm/{name}")
