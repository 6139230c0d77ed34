"""Discovery recipes (``kind: discover``): the schema and its checks, without jax or mujoco.

A discovery recipe names what the search trains on (a bench task, its two dataset agents, the dataset
scale and one setting), what it searches (a space of objectives), how (an evolution strategy and its
number of generations), how each candidate is scored (the inner training run of Table 6 and the mean
return over ``fitness.episodes`` episodes) and how the result is checked (``comparison``: the found
objective retrained with fresh seeds beside baselines, a bench run). docs/discovery.md lists every key.

Search spaces (``search.space``):
    coefficients: numeric hyper-parameters of a named objective (``search.objective``), e.g. CPO's
                  alpha and beta (``search.coefficients``); positive ones searched as their logarithm
    learned:      the learned g, psi, phi^-1 of ``mpo.learned_objective`` started at ``search.init``
                  (dpo: 2S-MPO; orpo, cpo: 1S-MPO; ta_mpo), with ``search.learn`` and ``search.hidden``
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

from mpo import recipe as core
from mpo.errors import ConfigError, check_positive
from mpo.es import StrategySpec
from mpo.recipe import ObjectiveSpec, build, fail

from .recipe import (AgentsSpec, EpisodesSpec, InnerRunSpec, RowSpec, RowStageSpec, SettingSpec, TrajectoryDataSpec,
                     dataset_seed, find_path, plan_stages)
from .recipe import recipe_from_dict as bench_recipe_from_dict


@dataclass
class SearchSpec:
    space: Literal["coefficients", "learned"] = "coefficients"
    # coefficients
    objective: ObjectiveSpec | None = None  # the starting objective (name or file, params)
    coefficients: list[str] = field(default_factory=list)  # its hyper-parameters to search
    # learned
    init: Literal["dpo", "orpo", "cpo", "ta_mpo"] = "orpo"
    learn: list[Literal["g", "psi", "phi_inv"]] | None = None  # default: every part of init's class
    hidden: int = 126  # hidden units per learned function (a multiple of 9)
    params: dict[str, Any] = field(default_factory=dict)  # init's hyper-parameters (beta, lam, alpha)
    logp_norm: list[float] | None = None  # (shift, scale) of psi's and phi^-1's hidden units; null: from the data
    margin_norm: list[float] | None = None  # (shift, scale) of g's hidden units; null: from the data
    hidden_input: Literal["affine", "squashed"] = "affine"  # what the hidden units see (mpo.learned)
    # both
    stages: list[RowStageSpec] | None = None  # the candidate's stage plan ("self" = the candidate); default as the bench

    def __post_init__(self):
        if self.hidden < 0 or self.hidden % 9:
            raise ConfigError(f"hidden: a multiple of 9 (the nine activations), got {self.hidden}")
        for k in ("logp_norm", "margin_norm"):
            v = getattr(self, k)
            if v is not None and (len(v) != 2 or not v[1] > 0):
                raise ConfigError(f"{k}: expected [shift, scale] with scale > 0, got {v}")


@dataclass
class FitnessSpec(EpisodesSpec):
    """How a member is scored: the mean return of ``agents`` agents trained with it, ``episodes`` each.

    ``common_seeds``: every member of every generation trains with the same shuffling keys and meets the
    same evaluation starts and action noise (drawn once from the search's seed), so fitnesses differ by
    the candidate, not by luck, across the whole search (common random numbers); false: new ones every
    generation, shared only within an antithetic pair (the shuffling) and within a generation (the
    evaluation). The comparison always uses fresh ones, so a search that fits its own seeds is caught
    there. docs/discovery.md, "How noisy is a fitness", measures what each buys."""

    agents: int = 1  # agents per member (different shuffling keys); the fitness is their mean
    common_seeds: bool = False

    def __post_init__(self):
        super().__post_init__()
        check_positive(self, integers=("agents",))


@dataclass
class TuningSpec:
    """An equal tuning budget for the baselines (``comparison.tuning``). Each baseline row with numeric
    hyper-parameters is searched like the found objective was: the strategy (default: the search's)
    over a coefficient space of those hyper-parameters (default: every numeric one, a positive one
    only if it is above 0, as it is searched in log space),
    ``strategy.population`` members for ``generations`` generations (default: the search's, so each
    row gets the found objective's budget of population x generations training runs), on each setting
    in ``settings`` (default: the search's), with agents seeded by ``seed`` (neither the search's
    nor the comparison's). The comparison then trains every row at its tuned values (the strategy's
    final mean, per setting) with the comparison's fresh seeds."""

    generations: int | None = None
    settings: list[str] | None = None  # names of comparison settings
    coefficients: dict[str, list[str]] = field(default_factory=dict)  # per baseline label
    strategy: StrategySpec | None = None
    seed: int = 2

    def __post_init__(self):
        if self.generations is not None:
            check_positive(self, integers=("generations",))


@dataclass
class ComparisonSpec:
    """The honest result: the found objective retrained with fresh agent seeds and evaluation starts,
    beside ``baselines``, on ``settings`` (default: the search's), as a bench run (Table 1's layout)."""

    settings: list[SettingSpec] | None = None
    baselines: list[RowSpec] = field(default_factory=list)
    agents: int = 25
    episodes: int = 100
    seed: int = 1  # agents' shuffling and evaluation starts; the datasets stay the search's
    tuning: TuningSpec | None = None  # null: the baselines as written

    def __post_init__(self):
        if self.agents < 2 or self.episodes < 1:
            raise ConfigError("agents: expected an integer >= 2 (standard errors); episodes: a positive integer")


@dataclass(kw_only=True)
class DiscoverRecipe:
    kind: Literal["discover"]
    name: str | None = None
    description: str | None = None
    task: Literal["tla", "hopper"]
    task_params: dict[str, Any] = field(default_factory=dict)
    agents: AgentsSpec
    dataset: TrajectoryDataSpec = field(default_factory=TrajectoryDataSpec)
    setting: SettingSpec
    search: SearchSpec = field(default_factory=SearchSpec)
    strategy: StrategySpec = field(default_factory=StrategySpec)  # mpo.es; the defaults are Table 7's
    generations: int = 256
    training: InnerRunSpec = field(default_factory=InnerRunSpec)
    fitness: FitnessSpec = field(default_factory=FitnessSpec)
    comparison: ComparisonSpec | None = field(default_factory=ComparisonSpec)
    output_dir: str | None = None
    nthread: int | None = None
    seed: int = 0

    def space(self, source: str = "<recipe>"):
        """The search space (``mpo.search_space.SearchSpace``); ``logp_norm`` null is filled in by the run."""
        return build_space(self.search, source, self.search.logp_norm or [0.0, 1.0])

    def plan(self, space, source: str = "<recipe>") -> list:
        """[(objective, epochs, learning rate), ...]; the candidate's stages carry ``space``'s base objective.
        The stages are planned once (validation's call) and kept on the recipe: a run's space differs
        from validation's only in its norms, which change no stage, so each call swaps the candidate in."""
        if "_stages" not in self.__dict__:
            self.__dict__["_stages"] = (space.base, plan_stages(space.base, self.search.stages, self.training, source,
                                                                "search"))
        planned_base, stages = self.__dict__["_stages"]
        return [(space.base if obj is planned_base else obj, ep, lr) for obj, ep, lr in stages]


EPISODE_KEYS = tuple(f.name for f in dataclasses.fields(EpisodesSpec))  # what the comparison's evaluation shares

# What each space reads of ``search`` (``stages`` is both's); a key of the other space that is set would
# be silently ignored, so validation refuses it (a user who switches spaces in an override meant something).
SPACE_KEYS = {"coefficients": ("objective", "coefficients"),
              "learned": ("init", "learn", "hidden", "params", "logp_norm", "margin_norm", "hidden_input")}


def check_space_keys(s: SearchSpec, source: str) -> None:
    """Refuse the other space's keys when set (not null, not empty, not their default), and a learned
    space that learns nothing."""
    defaults = SearchSpec()
    other = "learned" if s.space == "coefficients" else "coefficients"
    for key in SPACE_KEYS[other]:
        value = getattr(s, key)
        if value not in (None, [], {}) and value != getattr(defaults, key):
            raise fail(source, f"search.{key}", f"only read with search.space: {other} (search.space is {s.space!r}); "
                                                f"remove it (in an override: search.{key}={_flow(getattr(defaults, key))}), "
                                                f"or set search.space: {other}")
    if s.space == "learned" and s.learn is not None:
        if not s.learn:
            raise fail(source, "search.learn", "names no part to learn, so the search has nothing to change: list the "
                                               "parts (g, psi, phi_inv; those of search.init's class), or null for all")
        if len(set(s.learn)) != len(s.learn):
            raise fail(source, "search.learn", f"names a part twice: {s.learn}")


def _flow(value) -> str:
    import yaml

    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def build_space(s: SearchSpec, source: str, logp_norm, margin_norm=None):
    from mpo.search_space import SearchSpace

    try:
        if s.space == "coefficients":
            if s.objective is None:
                raise fail(source, "search.objective", "a coefficient search needs its starting objective, "
                                                       "e.g. {name: cpo, params: {alpha: 1.0, beta: 0.1}}")
            base = core.objective_from_spec(s.objective, source, "search.objective")
            return SearchSpace.coefficients(base, s.coefficients)
        return SearchSpace.learned(s.init, s.learn, s.hidden, logp_norm=tuple(logp_norm),
                                   margin_norm=tuple(margin_norm or s.margin_norm or (0.0, 1.0)),
                                   hidden_input=s.hidden_input, **s.params)
    except ConfigError as e:
        if str(e).startswith(source):
            raise
        key = "search.coefficients" if s.space == "coefficients" else \
            "search.learn" if "learnable parts" in str(e) else "search.params" if "hyper-parameter" in str(e) else "search"
        raise fail(source, key, str(e)) from None


def discovered_label(r: DiscoverRecipe) -> str:
    return f"discovered on {r.setting.name}"


def comparison_recipe(r: DiscoverRecipe, objective_file: str, output_dir: str, tuned: Mapping | None = None) -> dict:
    """The bench recipe (as data) of the comparison: baselines and the found objective, fresh seeds,
    the search's datasets. ``tuned``: {label: {setting: {hyper-parameter: value}}} from the tuning,
    which become the rows' ``setting_params``."""
    c = r.comparison
    settings = c.settings or [r.setting]
    stages = [core.to_dict(st) for st in r.search.stages] if r.search.stages else None
    row = {"label": discovered_label(r), "file": objective_file}
    if stages:
        row["stages"] = stages
    baselines = []
    for b in c.baselines:
        d = core.to_dict(b)
        for setting, values in (tuned or {}).get(b.label, {}).items():
            d.setdefault("setting_params", {})
            d["setting_params"][setting] = {**b.params_at(setting), **values}
        baselines.append(d)
    return {
        "kind": "mujoco", "name": f"{r.name}-comparison", "description": f"{r.name}: fresh-seed comparison",
        "task": r.task, "task_params": dict(r.task_params), "agents": core.to_dict(r.agents),
        "dataset": {**core.to_dict(r.dataset), "seed": dataset_seed(r)},
        "settings": [core.to_dict(s) for s in settings],
        "objectives": baselines + [row],
        "training": {**core.to_dict(r.training), "agents": c.agents},
        "evaluation": {**{k: v for k, v in core.to_dict(r.fitness).items() if k in EPISODE_KEYS},
                       "episodes": c.episodes, "reference_agents": True},
        "output_dir": output_dir, "nthread": r.nthread, "seed": c.seed,
    }


def tuning_recipes(r: DiscoverRecipe, run_dir: str, source: str = "<recipe>") -> list[tuple[str, str, dict]]:
    """[(baseline label, setting name, discovery recipe as data), ...]: one coefficient search per
    baseline row with numeric hyper-parameters and tuned setting (``comparison.tuning``), each its own
    run folder under ``<run_dir>/tuning/<setting>/<row>``; a row with none to tune (SFT) has none."""
    from mpo.search_space import SearchSpace

    from .recipe import objective_folder

    c = r.comparison
    t = c.tuning if c is not None else None
    if t is None:
        return []
    settings = {s.name: s for s in (c.settings or [r.setting])}
    out = []
    for name in t.settings or [r.setting.name]:
        setting = settings[name]
        for i, b in enumerate(c.baselines):
            params = b.params_at(name)
            obj = core.objective_from_spec(b, source, f"comparison.baselines.{i}", params)
            names = t.coefficients.get(b.label)
            if names is None:
                names = SearchSpace.startable(obj)
            if not names:
                continue
            spec = {"params": {k: obj.params[k] for k in obj.spec.params if k in params or k in names}}
            spec.update({"name": b.name} if b.name is not None else {"file": b.file})
            recipe = {**core.to_dict(r), "name": f"{r.name}-tuning-{name}-{objective_folder(b.label)}",
                      "setting": core.to_dict(setting), "comparison": None, "seed": t.seed,
                      "search": {"space": "coefficients", "objective": spec, "coefficients": list(names),
                                 **({"stages": [core.to_dict(st) for st in b.stages]} if b.stages else {})},
                      "generations": t.generations or r.generations,
                      "output_dir": f"{run_dir}/tuning/{name}/{objective_folder(b.label)}"}
            if t.strategy is not None:
                recipe["strategy"] = core.to_dict(t.strategy)
            out.append((b.label, name, recipe))
    return out


def recipe_from_dict(data: Mapping, source: str = "recipe") -> DiscoverRecipe:
    """The validated recipe, or a ConfigError naming file, key path, what was expected, nearest key."""
    r = build(DiscoverRecipe, data, source)
    if r.name is not None:
        core.check_folder_name(r.name, source, "name")
    if r.generations < 1:
        raise fail(source, "generations", f"expected a positive integer, got {r.generations}")
    for key in ("good", "bad"):
        p = getattr(r.agents, key)
        found = find_path(p, source)
        if found is None or not (found / "policy.safetensors").is_file():
            raise fail(source, f"agents.{key}", f"no checkpoint folder {p!r} (a folder with policy.safetensors)")
        setattr(r.agents, key, str(found))
    check_space_keys(r.search, source)
    space = r.space(source)
    plan = r.plan(space, source)
    if not any(obj is space.base for obj, _, _ in plan):
        raise fail(source, "search.stages", "no stage trains the candidate: add {objective: self, epochs: N}")
    if plan[0][0] is space.base and space.base.needs_reference and r.training.init == "random":
        raise fail(source, "search", f"{space.base.name!r} needs a reference policy, but agents start from random "
                                     "initialisation: give it an SFT stage first")
    if r.dataset.rows < r.training.minibatch_size:
        raise fail(source, "dataset.rows", f"{r.dataset.rows} rows is fewer than one minibatch")
    if r.comparison is not None:  # the comparison's bench recipe must validate too (the same schema)
        try:
            bench_recipe_from_dict(comparison_recipe(r, "<found objective>", "<run>/comparison") |
                                   {"objectives": [core.to_dict(b) for b in r.comparison.baselines] or
                                    [{"label": "SFT", "name": "sft"}]}, source)
        except ConfigError as e:
            raise fail(source, "comparison", str(e).removeprefix(f"{source}: ")) from None
        labels = [b.label for b in r.comparison.baselines]
        if discovered_label(r) in labels:
            raise fail(source, "comparison.baselines", f"{discovered_label(r)!r} is the found objective's row label")
        if r.comparison.tuning is not None:
            _check_tuning(r, labels, source)
    return r


def _check_tuning(r: DiscoverRecipe, labels: list[str], source: str) -> None:
    """``comparison.tuning`` names real settings and rows, keeps its seed apart, and every tuning
    search it implies validates (so a bad coefficient name fails now, not after the search)."""
    t, c = r.comparison.tuning, r.comparison
    names = [s.name for s in (c.settings or [r.setting])]
    for s in t.settings or []:
        if s not in names:
            raise fail(source, "comparison.tuning.settings", f"no comparison setting {s!r}; the settings are {names}")
    for label in t.coefficients:
        if label not in labels:
            raise fail(source, "comparison.tuning.coefficients", f"no baseline labelled {label!r}; the baselines are {labels}")
    if t.seed in (r.seed, c.seed):
        raise fail(source, "comparison.tuning.seed", f"{t.seed} is the search's or the comparison's seed "
                                                     f"({r.seed}, {c.seed}): tuning needs agents of its own")
    for label, setting, recipe in tuning_recipes(r, "<run>", source):
        try:
            recipe_from_dict(recipe, source)
        except ConfigError as e:
            raise fail(source, "comparison.tuning", f"tuning {label!r} on {setting!r}: {str(e).removeprefix(f'{source}: ')}") from None


def resolved(r: DiscoverRecipe, source: str | None = None) -> DiscoverRecipe:
    """A copy with the defaults a run fills in: name, output_dir, the candidate's stage plan."""
    name = core.default_name(r.name, source, "discover")
    space = r.space(source or "<recipe>")
    plan = r.plan(space, source or "<recipe>")
    stages = [RowStageSpec("self" if obj is space.base else obj.name, ep, lr) for obj, ep, lr in plan]
    search = dataclasses.replace(r.search, stages=stages)
    out = dataclasses.replace(r, name=name, output_dir=r.output_dir or f"runs/discover/{name}", search=search)
    out.__dict__["_stages"] = r.__dict__["_stages"]  # spelled out, the stages are the same
    return out
