"""RL recipes (``kind: rl``): the schema and its cross-field checks, without JAX.

``method: dnpg`` (chapter 2): a networked MDP (``network``), Algorithm 1's settings (``algorithm``) and
the checks to run (``checks``; a check set to null is skipped).
``method: ampo`` (chapter 3): AMPO and PPO on gymnax environments (``ampo``: environments, seeds, the
rows of the table, each a loss, a mirror map and step sizes, and ``mpo.rl.ampo.AMPOConfig`` settings).
``method: ampo_search`` (chapter 4): the piecewise-linear map phi_psi searched by an evolution strategy on
each environment of ``search.envs``, then every found map evaluated with fresh seeds beside the
``ampo.rows`` baselines on every ``ampo.envs`` (Table 1's layout).
``method: pmd_search`` (chapter 4, tabular): the mirror map of exact-Q PMD learned by OpenAI-ES on a
family of random Grid-Worlds (``pmd``), evaluated on held-out ones and on Oh et al.'s named
configurations beside the negative entropy and l2.
``recipe_from_dict(data, source)`` (what ``mpo validate`` and ``mpo rl`` call, through
``mpo.recipe.load``) returns a validated :class:`RLRecipe` or raises ``ConfigError`` naming the file,
the key path and the fix. docs/rl.md lists every key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

from mpo.es import StrategySpec
from mpo.recipe import build, check_field_types, check_folder_name, fail

from .networked import MAX_EXACT_ENTRIES


@dataclass
class NetworkSpec:
    graph: Literal["ring", "grid", "edges"] = "ring"
    agents: int = 8  # ring and edges: K
    rows: int = 2  # grid: rows x cols agents
    cols: int = 4
    edges: list[list[int]] = field(default_factory=list)  # graph: edges
    n_states: int = 2
    n_actions: int = 2
    kappa: float = 0.1  # coupling strength: P_k = (1 - kappa) L_k + kappa M_k
    gamma: float = 0.9
    concentration: float = 5.0  # Dirichlet concentration of the random kernels' rows (larger: rows closer)
    seed: int | None = None  # of the random kernels and rewards; null: the recipe's seed


@dataclass
class AlgorithmSpec:
    eta: float = 1.0  # NPG step: theta_k += eta / (1 - gamma) w_k
    w_radius: float | None = 10.0  # W, the ball of (10); null: no constraint (exact advantages only)
    samples: int = 20000  # N: Algorithm 2 draws per iteration, one projected-SGD step each
    sgd_step: float | None = None  # null: Corollary 5.2's W / (8 B (B W + 1/(1 - gamma)) sqrt N)
    alphas: list[float] | None = None  # Appendix B's alpha_0..alpha_r (null: all 1); cut at each run's radius


@dataclass
class IndependenceSpec:
    agents: int = 4
    iterations: int = 20


@dataclass
class DecaySpec:
    radii: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])
    policy_radius: int = 1  # besides the uniform policy: Algorithm 1's policy at this radius
    iterations: int = 50  # of exact Algorithm 1 to get that policy


@dataclass
class GapSpec:
    radii: list[int] = field(default_factory=lambda: [0, 1, 2, 3])
    iterations: int = 100  # with exact advantages
    sampled_iterations: int = 15  # with Algorithm 2's sampler (0: skip)


@dataclass
class ScalingSpec:
    agents: list[int] = field(default_factory=lambda: [4, 16, 64, 256, 1024])
    radius: int = 1
    iterations: int = 3  # timed iterations per K (the first includes compilation and is reported apart)
    samples: int = 1000
    exact_agents: list[int] = field(default_factory=lambda: [2, 4, 6, 8])  # centralized NPG by enumeration
    centralized_agents: list[int] = field(default_factory=lambda: [4, 8])  # centralized NPG, sampled, matched N
    max_seconds: float = 120.0  # stop growing a centralized K once an iteration takes longer


@dataclass
class ChecksSpec:
    independence: IndependenceSpec | None = field(default_factory=IndependenceSpec)
    decay: DecaySpec | None = field(default_factory=DecaySpec)
    gap: GapSpec | None = field(default_factory=GapSpec)
    scaling: ScalingSpec | None = field(default_factory=ScalingSpec)


@dataclass
class AMPORowSpec:
    """One row of the AMPO table: a loss, a mirror map and its step sizes, and AMPOConfig settings."""

    name: str
    loss: Literal["ampo", "ppo"] = "ampo"
    mirror_map: Any = "negentropy"  # a name (l2, negentropy, sinh, tanh, tsallis, ...) or {name: tsallis, q: 1.5}
    eta: float = 1.0
    eta_growth: float = 1.0  # eta_t = eta * eta_growth^t
    settings: dict[str, Any] = field(default_factory=dict)  # this row's AMPOConfig keys (PPO's learning rate, ...)


@dataclass
class AMPOSpec:
    envs: list[str] = field(default_factory=lambda: ["CartPole-v1", "Acrobot-v1"])
    seeds: int = 8
    settings: dict[str, Any] = field(default_factory=dict)  # AMPOConfig keys of every row (total_timesteps, ...)
    rows: list[AMPORowSpec] = field(default_factory=lambda: [AMPORowSpec("negentropy"), AMPORowSpec("l2", mirror_map="l2")])
    final_fraction: float = 0.1  # the table's return: the mean over this last fraction of the updates


@dataclass(frozen=True)
class MapStrategySpec(StrategySpec):
    """The evolution strategy of a map search (``mpo.es``); the defaults are Table 4's sep-CMA-ES."""

    name: Literal["open_es", "snes", "sep_cma_es"] = "sep_cma_es"
    population: int = 128
    sigma: float = 2.0  # in the search's coordinates, log psi (the thesis does not say what its are)


@dataclass
class MapSearchSpec:
    """Chapter 4's search over phi_psi for AMPO (``mpo.rl.ampo_search``): one search per environment."""

    envs: list[str] = field(default_factory=lambda: ["CartPole-v1"])  # Table 1's rows: "learned on <env>"
    pieces: int = 16  # n, the number of linear pieces of phi_psi
    scale: float = 1.0  # the start: psi proportional to (3 log 10, log 2, log 3/2, ...), times this
    eta: float = 0.9  # AMPO's step size in the search and in the learned rows (Table 3)
    strategy: MapStrategySpec = field(default_factory=MapStrategySpec)
    generations: int = 600
    seeds_per_member: int = 1  # training runs per member; all members of a generation share their seeds
    settings: dict[str, Any] = field(default_factory=dict)  # AMPOConfig keys over ampo.settings, search only


@dataclass(frozen=True)
class PMDStrategySpec(StrategySpec):
    """The evolution strategy of the Grid-World search; the defaults are Table 4's OpenAI-ES with chapter
    4's per-pair rank transform."""

    name: Literal["open_es", "snes", "sep_cma_es"] = "open_es"
    population: int = 512
    sigma: float = 0.5
    sigma_decay: float = 0.995
    learning_rate: float = 0.01
    shaping: Literal["centered_rank", "pair_rank"] = "pair_rank"


@dataclass
class GridFamilySpec:
    """Configurations ``random_config(first_seed .. first_seed + count - 1, shape, n_objects, n_walls)``."""

    count: int = 64
    first_seed: int = 0
    shape: list[int] = field(default_factory=lambda: [5, 5])
    n_objects: int = 2
    n_walls: int = 6


@dataclass
class PMDSearchSpec:
    """Chapter 4's Grid-World search (``mpo.rl.pmd_search``): phi_theta for exact-Q tabular PMD."""

    train: GridFamilySpec = field(default_factory=GridFamilySpec)
    test: GridFamilySpec = field(default_factory=lambda: GridFamilySpec(count=16, first_seed=1000))
    named: list[str] = field(default_factory=list)  # held-out Oh et al. configurations: dense, sparse, long, ...
    gamma: float = 0.99
    iterations: int = 128  # PMD iterations T per run (Table 2: 128)
    eta: float = 0.1  # PMD's step size in the search and for every map in the main table (Table 2)
    estimator: Literal["gae", "exact"] = "gae"  # gae: the thesis's SGD PMD (pmd_sgd); exact: exact-Q PMD
    sgd: dict[str, Any] = field(default_factory=dict)  # estimator gae: SGDPMDConfig keys (Table 2's by default)
    noise: float = 0.0  # estimator exact: Qhat = Q + noise U[-1, 1] per state and action (0: exact Q)
    init: Literal["negentropy", "l2"] = "negentropy"  # the search's start
    hidden: int | None = None  # hidden units of the learned map; null: 126 (gae, phi^-1) or 12 (exact, phi)
    objective: Literal["final", "mean"] = "final"  # fitness: mu . V^T, or the mean over t = 0 .. T
    strategy: PMDStrategySpec = field(default_factory=PMDStrategySpec)
    generations: int = 512
    baselines: list[Any] = field(default_factory=lambda: ["negentropy", "l2"])  # omega-potentials
    baseline_etas: list[float] = field(default_factory=list)  # every map also at these steps (held-out random)
    map_file: str | None = None  # a found map (<run>/search/map.json) to evaluate here instead of searching
    rise: float | None = None  # estimator gae: every member's phi^-1 scaled to this rise (shape only); null: free


@dataclass
class RLRecipe:
    kind: Literal["rl"]
    name: str
    method: Literal["dnpg", "ampo", "ampo_search", "pmd_search"] = "dnpg"
    description: str = ""
    seed: int = 0
    output_dir: str | None = None  # default runs/rl/<name>
    # method: dnpg (null: the defaults)
    network: NetworkSpec | None = None
    algorithm: AlgorithmSpec | None = None
    checks: ChecksSpec | None = None
    # method: ampo and ampo_search (null: the defaults)
    ampo: AMPOSpec | None = None
    # method: ampo_search (null: the defaults)
    search: MapSearchSpec | None = None
    # method: pmd_search (null: the defaults)
    pmd: PMDSearchSpec | None = None


def exact_entries(n_agents: int, n_states: int, n_actions: int) -> int:
    return n_states**n_agents * n_actions**n_agents * n_states**n_agents


def recipe_from_dict(data: Mapping, source: str = "recipe") -> RLRecipe:
    """The validated recipe, or a ConfigError naming file, key path, what was expected and the fix."""
    r = build(RLRecipe, data, source)  # types, unknown keys, and no NaN or infinity anywhere
    check_folder_name(r.name, source, "name")
    sections = {"network": "dnpg", "algorithm": "dnpg", "checks": "dnpg", "ampo": "ampo or ampo_search",
                "search": "ampo_search", "pmd": "pmd_search"}
    for key, methods in sections.items():
        if r.method not in methods.split(" or "):
            _absent(r, data, source, key, methods)
    if r.method in ("ampo", "ampo_search"):
        r = _check_ampo(r, data, source)
        return _check_search(r, source) if r.method == "ampo_search" else r
    if r.method == "pmd_search":
        return _check_pmd(r, source)
    r = dataclasses.replace(r, network=r.network or NetworkSpec(), algorithm=r.algorithm or AlgorithmSpec(),
                            checks=r.checks or ChecksSpec())
    n, a, c = r.network, r.algorithm, r.checks
    _positive(source, {"network.n_states": (n.n_states, 2), "network.n_actions": (n.n_actions, 1),
                       "network.agents": (n.agents, 1), "network.rows": (n.rows, 1), "network.cols": (n.cols, 1),
                       "algorithm.samples": (a.samples, 1)})
    if not 0.0 <= n.kappa <= 1.0:
        raise fail(source, "network.kappa", f"expected a number in [0, 1], got {n.kappa}")
    if not 0.0 < n.gamma < 1.0:
        raise fail(source, "network.gamma", f"expected a number in (0, 1), got {n.gamma}")
    for where, x in (("network.concentration", n.concentration), ("algorithm.eta", a.eta),
                     ("algorithm.w_radius", a.w_radius), ("algorithm.sgd_step", a.sgd_step)):
        if x is not None and x <= 0:
            raise fail(source, where, f"expected a number > 0, got {x}")
    if a.alphas is not None and (not a.alphas or min(a.alphas) < 0):
        raise fail(source, "algorithm.alphas", f"expected a non-empty list of numbers >= 0, got {a.alphas}")
    if n.graph == "edges":
        for i, e in enumerate(n.edges):
            if len(e) != 2 or not all(0 <= v < n.agents for v in e) or e[0] == e[1]:
                raise fail(source, f"network.edges.{i}", f"expected [i, j] with two different agents in "
                                                         f"0..{n.agents - 1}, got {e}")
    elif n.edges:
        raise fail(source, "network.edges", f"only read with graph: edges (graph is {n.graph!r}); remove it")
    if c.independence:
        _positive(source, {"checks.independence.agents": (c.independence.agents, 1),
                           "checks.independence.iterations": (c.independence.iterations, 1)})
        _exact_fits(source, "checks.independence.agents", c.independence.agents, n)
    k = n_agents(n)
    sampled = bool(c.gap and c.gap.sampled_iterations) or bool(c.scaling)
    if sampled and a.w_radius is None:
        raise fail(source, "algorithm.w_radius", "the sampled runs (checks.gap.sampled_iterations, checks.scaling) "
                                                  "need a finite W for projected SGD; set a number, e.g. 10")
    if c.decay:
        _radii(source, "checks.decay.radii", c.decay.radii)
        _positive(source, {"checks.decay.policy_radius": (c.decay.policy_radius, 0),
                           "checks.decay.iterations": (c.decay.iterations, 0)})
        _exact_fits(source, "network.agents", k, n)
    if c.gap:
        _radii(source, "checks.gap.radii", c.gap.radii)
        _positive(source, {"checks.gap.iterations": (c.gap.iterations, 1),
                           "checks.gap.sampled_iterations": (c.gap.sampled_iterations, 0)})
        _exact_fits(source, "network.agents", k, n)
    if a.alphas is not None:
        used = [c.decay.policy_radius] if c.decay else []
        used += (c.gap.radii if c.gap else []) + ([c.scaling.radius] if c.scaling else [])
        if used and len(a.alphas) < max(used) + 1:
            raise fail(source, "algorithm.alphas", f"{len(a.alphas)} values, but radius {max(used)} is used: give "
                                                    f"alpha_0..alpha_{max(used)} ({max(used) + 1} values)")
    if c.scaling:
        s = c.scaling
        if not s.agents:
            raise fail(source, "checks.scaling.agents", "expected at least one network size")
        for what, sizes in (("agents", s.agents), ("exact_agents", s.exact_agents),
                            ("centralized_agents", s.centralized_agents)):
            for i, x in enumerate(sizes):
                if x < 1:
                    raise fail(source, f"checks.scaling.{what}.{i}", f"expected a positive number of agents, got {x}")
        for i, x in enumerate(s.exact_agents):
            _exact_fits(source, f"checks.scaling.exact_agents.{i}", x, n)
        if n.graph != "ring":
            raise fail(source, "checks.scaling", "the scaling check grows a ring of K agents; use graph: ring "
                                                  "(or set checks.scaling: null)")
        _positive(source, {"checks.scaling.radius": (s.radius, 0), "checks.scaling.iterations": (s.iterations, 2),
                           "checks.scaling.samples": (s.samples, 1)})
        if s.max_seconds <= 0:
            raise fail(source, "checks.scaling.max_seconds", f"expected a number > 0, got {s.max_seconds}")
    return r


def _check_ampo(r: RLRecipe, data: Mapping, source: str) -> RLRecipe:
    """method: ampo: no dnpg sections; every row's AMPOConfig builds for every environment name."""
    from mpo.errors import ConfigError, nearest

    from .ampo import AMPOConfig, env_problem
    from .projections import as_potential

    a = r.ampo if r.ampo is not None else AMPOSpec()
    if a.seeds < 1:
        raise fail(source, "ampo.seeds", f"expected a positive integer, got {a.seeds}")
    if not a.envs or not a.rows:
        raise fail(source, "ampo", "expected at least one environment (envs) and one row (rows)")
    if not 0.0 < a.final_fraction <= 1.0:
        raise fail(source, "ampo.final_fraction", f"expected a number in (0, 1], got {a.final_fraction}")
    keys = [f.name for f in dataclasses.fields(AMPOConfig)]
    for i, env in enumerate(a.envs):
        why = env_problem(env)
        if why:
            raise fail(source, f"ampo.envs.{i}", why)
    a = dataclasses.replace(a, rows=[_found_map_file(row, source, i) for i, row in enumerate(a.rows)])
    names = [row.name for row in a.rows]
    for i, row in enumerate(a.rows):
        check_folder_name(row.name, source, f"ampo.rows.{i}.name")
        if names.index(row.name) != i:
            raise fail(source, f"ampo.rows.{i}.name", f"row {row.name!r} is named twice")
        for where, settings in (("ampo.settings", a.settings), (f"ampo.rows.{i}.settings", row.settings)):
            for k in settings:
                if k not in keys or k in ("env", "loss", "mirror_map", "eta", "eta_growth"):
                    raise fail(source, f"{where}.{k}", f"not an AMPOConfig setting (loss, mirror_map, eta and "
                                                       f"eta_growth are row keys).{nearest(k, keys)}")
            check_field_types(AMPOConfig, settings, source, where)  # a string for a number or a flag stops here
        if row.loss == "ampo":  # the map alone first, so that its errors name its key
            try:
                as_potential(row.mirror_map)
            except ConfigError as e:
                raise fail(source, f"ampo.rows.{i}.mirror_map", str(e)) from None
        for env in a.envs:
            try:
                AMPOConfig(env=env, loss=row.loss, mirror_map=row.mirror_map, eta=row.eta, eta_growth=row.eta_growth,
                           **{**a.settings, **row.settings})
            except ConfigError as e:
                raise fail(source, f"ampo.rows.{i}", str(e)) from None
    return dataclasses.replace(r, ampo=a)


def _found_map_file(row: AMPORowSpec, source: str, i: int) -> AMPORowSpec:
    """A row's ``mirror_map: {file: PATH}`` found as every recipe path is (``mpo.recipe.find_path``: the
    current folder, then the recipe's) and recorded as the absolute path it resolved to."""
    from mpo.recipe import find_path

    mm = row.mirror_map
    if not (isinstance(mm, Mapping) and isinstance(mm.get("file"), str)):
        return row
    found = find_path(mm["file"], source)
    if found is None:
        raise fail(source, f"ampo.rows.{i}.mirror_map.file", f"{mm['file']}: mirror-map file not found (looked in the "
                                                             f"current folder and beside the recipe; `mpo rl` with "
                                                             f"method ampo_search writes one: <run folder>/search/<env>/map.json)")
    return dataclasses.replace(row, mirror_map={**mm, "file": str(found)})


def _absent(r: RLRecipe, data: Mapping, source: str, key: str, methods: str) -> RLRecipe:
    if data.get(key) is not None:
        raise fail(source, key, f"only read with method: {methods}; remove it for method: {r.method}")
    return r


def _check_search(r: RLRecipe, source: str) -> RLRecipe:
    """method: ampo_search: the search's environments, sizes and inner-run settings build an AMPOConfig."""
    from mpo.errors import ConfigError, nearest

    from .ampo import AMPOConfig, env_problem

    s = r.search if r.search is not None else MapSearchSpec()
    if not s.envs:
        raise fail(source, "search.envs", "expected at least one environment to learn a map on")
    for i, env in enumerate(s.envs):
        why = env_problem(env)
        if why:
            raise fail(source, f"search.envs.{i}", why)
        if s.envs.index(env) != i:
            raise fail(source, f"search.envs.{i}", f"{env} is named twice")
    _positive(source, {"search.pieces": (s.pieces, 2), "search.generations": (s.generations, 1),
                       "search.seeds_per_member": (s.seeds_per_member, 1)})
    for where, x in (("search.scale", s.scale), ("search.eta", s.eta)):
        if not x > 0:
            raise fail(source, where, f"expected a number > 0, got {x}")
    keys = [f.name for f in dataclasses.fields(AMPOConfig)]
    for k in s.settings:
        if k not in keys or k in ("env", "loss", "mirror_map", "eta", "eta_growth"):
            raise fail(source, f"search.settings.{k}", f"not an AMPOConfig setting (the search sets loss, mirror_map "
                                                       f"and eta itself).{nearest(k, keys)}")
    check_field_types(AMPOConfig, s.settings, source, "search.settings")
    rows = {row.name for row in r.ampo.rows}
    for i, env in enumerate(s.envs):
        if learned_row_name(env) in rows:
            raise fail(source, f"search.envs.{i}", f"the learned map's row {learned_row_name(env)!r} is also an "
                                                   f"ampo.rows name; rename that row")
        try:
            search_config(r.ampo, s, env)
        except ConfigError as e:
            raise fail(source, "search.settings", str(e)) from None
    return dataclasses.replace(r, search=s)


def _check_pmd(r: RLRecipe, source: str) -> RLRecipe:
    """method: pmd_search: the families draw, the named configurations exist, the baselines are maps."""
    from mpo.errors import ConfigError, nearest

    from .gridworld import OH_CONFIGS, random_config
    from .projections import as_potential

    p = r.pmd if r.pmd is not None else PMDSearchSpec()
    if not 0.0 < p.gamma < 1.0:  # before the families, which are drawn with it
        raise fail(source, "pmd.gamma", f"expected a number in (0, 1), got {p.gamma}")
    for fam in ("train", "test"):
        g = getattr(p, fam)
        if len(g.shape) != 2:
            raise fail(source, f"pmd.{fam}.shape", f"expected [rows, cols], got {g.shape}")
        _positive(source, {f"pmd.{fam}.count": (g.count, 1), f"pmd.{fam}.shape.0": (g.shape[0], 1),
                           f"pmd.{fam}.shape.1": (g.shape[1], 1),
                           f"pmd.{fam}.n_walls": (g.n_walls, 0), f"pmd.{fam}.first_seed": (g.first_seed, 0)})
        if g.n_objects < 1:  # the reward is picking objects up: without one it is zero everywhere
            raise fail(source, f"pmd.{fam}.n_objects", f"expected at least 1 object, got {g.n_objects}: a Grid-World's "
                                                       f"only reward is for picking up objects, so with none every policy "
                                                       f"is worth 0 and there is nothing to learn or compare")
        try:
            random_config(g.first_seed, shape=tuple(g.shape), n_objects=g.n_objects, n_walls=g.n_walls, gamma=p.gamma)
        except ConfigError as e:
            raise fail(source, f"pmd.{fam}", str(e)) from None
    tr, te = p.train, p.test
    if (tr.shape, tr.n_objects, tr.n_walls) == (te.shape, te.n_objects, te.n_walls) and \
            max(tr.first_seed, te.first_seed) < min(tr.first_seed + tr.count, te.first_seed + te.count):
        raise fail(source, "pmd.test.first_seed", f"the held-out seeds {te.first_seed}..{te.first_seed + te.count - 1} "
                                                  f"overlap the training seeds {tr.first_seed}..{tr.first_seed + tr.count - 1}")
    for i, name in enumerate(p.named):
        if name not in OH_CONFIGS:
            raise fail(source, f"pmd.named.{i}", f"unknown configuration {name!r}; known: {', '.join(OH_CONFIGS)}."
                                                 f"{nearest(str(name), list(OH_CONFIGS))}")
    _positive(source, {"pmd.iterations": (p.iterations, 1), "pmd.generations": (p.generations, 1)})
    if p.hidden is not None:
        _positive(source, {"pmd.hidden": (p.hidden, 0)})
    if not p.noise >= 0:
        raise fail(source, "pmd.noise", f"expected a number >= 0 (0: exact Q), got {p.noise}")
    if p.estimator == "gae":
        if p.noise:
            raise fail(source, "pmd.noise", "only read with estimator: exact (GAE has its own estimation error)")
        from .pmd_sgd import SGDPMDConfig, n_params

        keys = [f.name for f in dataclasses.fields(SGDPMDConfig) if f.name not in ("iterations", "eta")]
        for k in p.sgd:
            if k not in keys:
                raise fail(source, f"pmd.sgd.{k}", f"not an SGD PMD setting (iterations and eta are pmd's own keys)."
                                                   f"{nearest(k, keys)} Valid: {', '.join(keys)}")
        try:
            sgd_config(p)
            n_params(p.hidden if p.hidden is not None else 126)
        except ConfigError as e:
            raise fail(source, "pmd.sgd" if "hidden" not in str(e) else "pmd.hidden", str(e)) from None
        if p.rise is not None and (isinstance(p.rise, bool) or not p.rise > 0):  # inf: refused by the loader
            raise fail(source, "pmd.rise", f"expected a number > 0 (the negative entropy's rise is ln 1000 = 6.908) "
                                           f"or null, got {p.rise!r}")
    elif p.sgd or p.rise is not None:
        key = "pmd.sgd" if p.sgd else "pmd.rise"
        raise fail(source, key, "only read with estimator: gae; remove it")
    for where, x in [("pmd.eta", p.eta)] + [(f"pmd.baseline_etas.{i}", x) for i, x in enumerate(p.baseline_etas)]:
        if not x > 0:
            raise fail(source, where, f"expected a number > 0, got {x}")
    for i, b in enumerate(p.baselines):
        try:
            as_potential(b)
        except ConfigError as e:
            raise fail(source, f"pmd.baselines.{i}", str(e)) from None
    hidden = p.hidden if p.hidden is not None else (126 if p.estimator == "gae" else 12)
    p = dataclasses.replace(p, hidden=hidden)
    if p.map_file is not None:
        p = dataclasses.replace(p, map_file=_pmd_map_file(p, source))
    return dataclasses.replace(r, pmd=p)


def _pmd_map_file(p: PMDSearchSpec, source: str) -> str:
    """``pmd.map_file`` found as every recipe path is, read now (a wrong file fails before work), and
    recorded as the absolute path it resolved to."""
    from mpo.errors import ConfigError
    from mpo.recipe import find_path

    found = find_path(p.map_file, source) if isinstance(p.map_file, str) else None
    if found is None:
        raise fail(source, "pmd.map_file", f"{p.map_file}: map file not found (looked in the current folder and "
                                           "beside the recipe; `mpo rl` with method pmd_search writes one: "
                                           "<run folder>/search/map.json)")
    if p.estimator == "gae":
        from .pmd_sgd import load_psi as load, n_params
    else:
        from .learned_maps import load_theta as load, n_params
    try:
        size = load(found).size
    except ConfigError as e:
        raise fail(source, "pmd.map_file", str(e)) from None
    if size != n_params(p.hidden):
        raise fail(source, "pmd.map_file", f"{found}: {size} parameters, but estimator {p.estimator} with hidden "
                                           f"{p.hidden} has {n_params(p.hidden)}; set pmd.hidden to the map's")
    return str(found)


def sgd_config(p: PMDSearchSpec):
    """estimator gae: the SGD PMD settings (``pmd_sgd.SGDPMDConfig``) with pmd's iterations and eta."""
    from .pmd_sgd import SGDPMDConfig

    return SGDPMDConfig(iterations=p.iterations, eta=p.eta, **p.sgd)


def learned_row_name(env: str) -> str:
    """The evaluation's row for the map learned on ``env`` (Table 1: "learned on <env>")."""
    return f"learned-{env}"


def search_config(a: AMPOSpec, s: MapSearchSpec, env: str):
    """The AMPOConfig of the search's inner runs on ``env``: ampo.settings, then search.settings, with
    the thesis's start map (its widths are replaced by each member's)."""
    from .ampo import AMPOConfig

    return AMPOConfig(env=env, mirror_map={"name": "piecewise_linear", "pieces": s.pieces, "scale": s.scale},
                      eta=s.eta, **{**a.settings, **s.settings})


def n_agents(n: NetworkSpec) -> int:
    return n.rows * n.cols if n.graph == "grid" else n.agents


def _positive(source, items: dict):
    for where, (x, lo) in items.items():
        if x < lo:
            raise fail(source, where, f"expected an integer >= {lo}, got {x}")


def _radii(source, where, radii):
    if not radii:
        raise fail(source, where, "expected at least one radius, e.g. [0, 1, 2]")
    for i, x in enumerate(radii):
        if x < 0:
            raise fail(source, f"{where}.{i}", f"expected a radius >= 0, got {x}")


def _exact_fits(source, where, k, n: NetworkSpec):
    e = exact_entries(k, n.n_states, n.n_actions)
    if e > MAX_EXACT_ENTRIES:
        raise fail(source, where, f"{k} agents with {n.n_states} states and {n.n_actions} actions need an exact "
                                   f"global model of {e:.1e} entries (limit {MAX_EXACT_ENTRIES:.0e}): use fewer agents "
                                   f"for the exact checks (8 with 2 states and 2 actions fit)")


def resolved(r: RLRecipe, source: str | None = None) -> RLRecipe:
    """Defaults spelled out: the output folder and the network's seed (``source`` is not needed: the
    name is required)."""
    out = r.output_dir or f"runs/rl/{r.name}"
    if r.method != "dnpg":
        return dataclasses.replace(r, output_dir=out)
    net = dataclasses.replace(r.network, seed=r.seed if r.network.seed is None else r.network.seed)
    return dataclasses.replace(r, output_dir=out, network=net)
