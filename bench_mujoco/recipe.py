"""Bench recipes (``kind: mujoco``): the schema and its cross-field checks, without jax or mujoco.

A recipe names a task, its two dataset agents, the dataset scale, the settings (table columns), the
objectives (table rows) with their hyper-parameters and stage plans, the training and evaluation
settings, the output folder and the seed. ``recipe_from_dict(data, source)`` (what ``mpo validate``
and ``mpo bench`` call) returns a validated :class:`BenchRecipe` or raises ``ConfigError`` naming the
file, the key path, what was expected and the nearest valid key. docs/bench.md lists every key.

Stage plans: an objective entry may give ``stages`` explicitly; otherwise a two-step objective
(``Objective.two_step``: DPO, IPO, SimPO, R-DPO, KTO, f-DPO) gets ``training.sft_epochs`` of SFT and
then ``training.epochs - training.sft_epochs`` of itself (the thesis: 10 + 2), and every other
objective ``training.epochs`` of itself (12). The resolved recipe a run writes spells the plan out.

The plan: validation turns the recipe into its cells once (``BenchRecipe.cells()``: every (setting,
row) with its stages of objective, epochs and learning rate, each objective built once); the checks,
the resolved recipe and the runner all read those cells.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping, NamedTuple

import mpo
from mpo import recipe as core
from mpo.errors import ConfigError, check_positive, nearest
from mpo.recipe import ObjectiveSpec, build, fail

from .dataset import Setting

EXPERTS_DIR = Path(__file__).resolve().parent / "experts"


@dataclass
class AgentsSpec:
    good: str  # checkpoint folder: TLA's target agent, Hopper's expert
    bad: str  # TLA's original agent, Hopper's bad agent


@dataclass
class TrajectoryDataSpec:
    rows: int = 1280
    trajectory_length: int = 1000
    judge_temperature: float = 10.0
    cache_dir: str = "runs/bench_cache"
    seed: int | None = None  # the datasets' seed (default: the recipe's seed); a discovery's comparison keeps
    #                          its search's datasets while its agents and evaluation starts are fresh

    def __post_init__(self):
        if self.rows < 2:
            raise ConfigError(f"rows: expected an integer >= 2, got {self.rows}")
        check_positive(self, integers=("trajectory_length",))
        if self.judge_temperature < 0:
            raise ConfigError(f"judge_temperature: expected a number >= 0 (0 = always the higher return), "
                              f"got {self.judge_temperature}")


SettingSpec = Setting  # a recipe's setting is the dataset's (bench_mujoco.dataset.Setting)


@dataclass
class RowStageSpec:
    objective: str  # an objective name ("sft", ...) or "self": the row's own objective
    epochs: int
    learning_rate: float | None = None  # default: training.learning_rate

    def __post_init__(self):
        check_positive(self, integers=("epochs",), numbers=("learning_rate",) if self.learning_rate is not None else ())


@dataclass(kw_only=True)
class RowSpec(ObjectiveSpec):
    """A table row: an objective (``name`` or ``file``, ``params``) with its label and stage plan."""

    label: str  # the table row, e.g. "DPO" or "TA-MPO (t^2)"
    setting_params: dict[str, dict[str, Any]] = field(default_factory=dict)  # per-setting overrides
    stages: list[RowStageSpec] | None = None

    def __post_init__(self):
        super().__post_init__()
        if not re.fullmatch(r"[^/\\\n]{1,80}", self.label):
            raise ConfigError(f"label: 1-80 characters without '/', got {self.label!r}")

    def params_at(self, setting: str) -> dict[str, Any]:
        """The row's hyper-parameters on ``setting``: ``params`` with that setting's overrides on top."""
        return {**self.params, **self.setting_params.get(setting, {})}


@dataclass
class InnerRunSpec:
    """One offline training run (Table 6): what every agent of a cell, or every ES member, goes through."""

    epochs: int = 12
    sft_epochs: int = 10  # SFT epochs before a two-step objective (the rest of `epochs` are its own)
    minibatch_size: int = 2
    learning_rate: float = 1e-3
    max_grad_norm: float = 1.3
    init: Literal["bad", "random"] = "bad"  # TLA: from the original agent; Hopper: random

    def __post_init__(self):
        check_positive(self, integers=("epochs", "minibatch_size", *(("agents",) if hasattr(self, "agents") else ())),
                       numbers=("learning_rate", "max_grad_norm"))
        if not 0 <= self.sft_epochs < self.epochs:
            raise ConfigError(f"sft_epochs: expected 0 <= sft_epochs < epochs ({self.epochs}), got {self.sft_epochs}")


@dataclass
class OfflineTrainingSpec(InnerRunSpec):
    agents: int = 25  # agents per cell (seeds), trained together (vmap)


@dataclass
class EpisodesSpec:
    """How a trained agent is scored: its mean return over ``episodes`` episodes."""

    episodes: int = 100  # per agent, the same start states for every agent
    engine: Literal["mujoco", "mjx"] = "mujoco"
    deterministic: bool = False  # False: actions sampled from the policy, as the data were
    episode_length: int = 1000

    def __post_init__(self):
        check_positive(self, integers=("episodes", "episode_length"))


@dataclass
class EvaluationSpec(EpisodesSpec):
    reference_agents: bool = True  # also evaluate the two dataset agents (table rows)


class PlannedStage(NamedTuple):
    objective: "mpo.Objective"
    epochs: int
    learning_rate: float


class Cell(NamedTuple):
    """One table cell of the plan: a setting, a row (its index and spec) and the row's stages there."""

    setting: SettingSpec
    row: int
    spec: RowSpec
    stages: tuple[PlannedStage, ...]
    objective: "mpo.Objective"  # the row's own, with this setting's parameters (its "self" stages')


@dataclass(kw_only=True)
class BenchRecipe:
    kind: Literal["mujoco"]
    name: str | None = None
    description: str | None = None
    task: Literal["tla", "hopper"]
    task_params: dict[str, Any] = field(default_factory=dict)  # e.g. {leg_penalty: 16.0}
    agents: AgentsSpec
    dataset: TrajectoryDataSpec = field(default_factory=TrajectoryDataSpec)
    settings: list[SettingSpec]
    objectives: list[RowSpec]
    training: OfflineTrainingSpec = field(default_factory=OfflineTrainingSpec)
    evaluation: EvaluationSpec = field(default_factory=EvaluationSpec)
    output_dir: str | None = None
    nthread: int | None = None  # simulation threads (default: all cores)
    seed: int = 0

    # -- the plan (not recipe keys) ----------------------------------------------------------------------
    def cells(self, source: str = "<recipe>") -> tuple[Cell, ...]:
        """Every (setting, row) with its stages, settings outer: built on the first call (validation's)
        and kept on the recipe, so every reader sees the same objects."""
        if "_cells" not in self.__dict__:
            self.__dict__["_cells"] = build_plan(self, source)
        return self.__dict__["_cells"]

    def cell(self, i: int, setting: str) -> Cell:
        return next(c for c in self.cells() if c.row == i and c.setting.name == setting)

    def plan(self, i: int, setting: str) -> list[PlannedStage]:
        """[(objective, epochs, learning rate), ...] of row ``i`` in ``setting``."""
        return list(self.cell(i, setting).stages)

    def objective(self, i: int, setting: str) -> "mpo.Objective":
        """Row ``i``'s own objective with ``setting``'s parameters."""
        return self.cell(i, setting).objective


# ---------------------------------------------------------------------------------------------------


def dataset_seed(r) -> int:
    """The seed the datasets are drawn from: ``dataset.seed``, or the recipe's seed (a bench or a
    discovery recipe)."""
    return r.seed if r.dataset.seed is None else r.dataset.seed


def find_path(p: str, source: str) -> Path | None:
    """A path relative to the current folder, the recipe's folder or the shipped experts (``ant_original``)."""
    return core.find_path(p, source, also=(EXPERTS_DIR,))


objective_folder = core.label_folder  # a row's cell folder


def _objective(spec: RowSpec, setting: str, source: str, where: str) -> "mpo.Objective":
    params = spec.params_at(setting)
    pwhere = f"{where}.setting_params.{setting}" if setting in spec.setting_params else f"{where}.params"
    return core.objective_from_spec(spec, source, where, params, pwhere)


def build_plan(r: BenchRecipe, source: str) -> tuple[Cell, ...]:
    """The recipe's cells, each row's objective built once per setting (``BenchRecipe.cells``)."""
    cells = []
    for s in r.settings:
        for i, spec in enumerate(r.objectives):
            own = _objective(spec, s.name, source, f"objectives.{i}")
            stages = plan_stages(own, spec.stages, r.training, source, f"objectives.{i}")
            cells.append(Cell(s, i, spec, tuple(PlannedStage(*st) for st in stages), own))
    return tuple(cells)


def plan_stages(own: "mpo.Objective", stages: list[RowStageSpec] | None, training: InnerRunSpec, source: str,
                where: str) -> list:
    """[(objective, epochs, learning rate), ...]: ``stages`` spelled out ("self" is ``own``), or the
    default plan: SFT then ``own`` for a two-step objective, ``own`` alone otherwise (module docstring)."""
    lr = training.learning_rate
    if stages is not None:
        out = []
        for j, st in enumerate(stages):
            slr = st.learning_rate if st.learning_rate is not None else lr
            if st.objective == "self":
                out.append((own, st.epochs, slr))
            else:
                try:
                    out.append((mpo.objective(st.objective), st.epochs, slr))
                except ConfigError as e:
                    raise fail(source, f"{where}.stages.{j}.objective", f"{e} (or 'self')") from None
        return out
    t = training
    if own.two_step and own.name != "sft" and t.sft_epochs > 0:
        return [(mpo.objective("sft"), t.sft_epochs, lr), (own, t.epochs - t.sft_epochs, lr)]
    return [(own, t.epochs, lr)]


def recipe_from_dict(data: Mapping, source: str = "recipe") -> BenchRecipe:
    """The validated recipe, or a ConfigError naming file, key path, what was expected, nearest key."""
    r = build(BenchRecipe, data, source)
    if r.name is not None:
        core.check_folder_name(r.name, source, "name")
    from .tasks import get_task

    try:
        get_task(r.task, **r.task_params)
    except ConfigError as e:
        raise fail(source, "task_params", str(e)) from None
    for key in ("good", "bad"):
        p = getattr(r.agents, key)
        found = find_path(p, source)
        if found is None or not (found / "policy.safetensors").is_file():
            raise fail(source, f"agents.{key}", f"no checkpoint folder {p!r} (a folder with policy.safetensors; "
                                                 f"looked in the current folder, {Path(source).parent} and "
                                                 f"{EXPERTS_DIR}; train one with `mpo bench experts`)")
        setattr(r.agents, key, str(found))
    if not r.settings:
        raise fail(source, "settings", "expected at least one setting, e.g. [{name: base, kind: base}]")
    if not r.objectives:
        raise fail(source, "objectives", "expected at least one objective, e.g. [{label: DPO, name: dpo}]")
    for what, items, key in (("setting", r.settings, "name"), ("objective", r.objectives, "label")):
        names = [getattr(x, key) for x in items]
        for i, n in enumerate(names):
            if names.index(n) != i:
                raise fail(source, f"{what}s.{i}.{key}", f"{n!r} is used twice; {what} {key}s must differ")
    core.check_label_folders([o.label for o in r.objectives], source, lambda i: f"objectives.{i}.label")
    setting_names = [s.name for s in r.settings]
    if r.dataset.rows < r.training.minibatch_size:
        raise fail(source, "dataset.rows", f"{r.dataset.rows} rows is fewer than one minibatch "
                                            f"(training.minibatch_size = {r.training.minibatch_size})")
    for i, spec in enumerate(r.objectives):
        for s in spec.setting_params:
            if s not in setting_names:
                raise fail(source, f"objectives.{i}.setting_params.{s}",
                            f"no such setting; settings are {', '.join(setting_names)}.{nearest(s, setting_names)}")
    for cell in r.cells(source):
        if cell.stages[0].objective.needs_reference and r.training.init == "random":
            raise fail(source, f"objectives.{cell.row}",
                        f"{cell.stages[0].objective.name!r} needs a reference policy, but agents start from random "
                        "initialisation: give it an SFT stage first (its reference is then the SFT policy)")
    return r


def resolved(r: BenchRecipe, source: str | None = None) -> BenchRecipe:
    """A copy with the defaults a run fills in: name, output_dir, explicit stage plans (read from the
    plan, which the copy keeps: spelling the stages out changes no cell)."""
    name = core.default_name(r.name, source, "bench")
    cells = r.cells(source or "<recipe>")
    objs = []
    for i, spec in enumerate(r.objectives):
        if spec.stages is None:
            first = next(c.stages for c in cells if c.row == i)  # the first setting's
            plan = [RowStageSpec("self" if j == len(first) - 1 else st.objective.name, st.epochs, st.learning_rate)
                    for j, st in enumerate(first)]
            spec = dataclasses.replace(spec, stages=plan)
        objs.append(spec)
    out = dataclasses.replace(r, name=name, output_dir=r.output_dir or f"runs/bench/{name}", objectives=objs)
    out.__dict__["_cells"] = tuple(c._replace(spec=objs[c.row]) for c in cells)
    return out
