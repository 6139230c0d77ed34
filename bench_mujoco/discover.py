"""``mpo discover RECIPE``: evolution strategies search a space of preference objectives on the bench.

Each generation the strategy (``mpo.es``: evosax underneath) proposes a population of points of the
search space (``mpo.search_space``); every member trains one agent on the setting's preference data
with the objective at its point, and its fitness is that agent's mean return over
``fitness.episodes`` episodes. Read top to bottom, ``run`` is the whole search:

1. datasets (the bench's, from its cache) and the starting agents;
2. the search: per generation, one compiled training program for the whole population (the
   members' coordinates are a vmapped argument, ``offline.train_agents(theta=...)``). Stages before
   the candidate's (the SFT stage of a two-step class) do not depend on the candidate, so one agent
   trains through them and every member starts from it. Antithetic partners share their shuffling key
   (``mpo.es.member_keys``), and every member meets the same evaluation starts, so a pair's fitnesses
   differ by the sign of its perturbation only. A member whose training diverges gets no fitness (the
   worst rank), is logged, and the search goes on;
3. the answer: the strategy's mean (not its best member, whose fitness is selection-biased) as an
   objective file, its gradient landscape with the training pairs, the fitness curve;
4. the comparison: the answer retrained with fresh agent seeds and evaluation starts beside the
   baselines, on every comparison setting, by ``mpo bench`` (Table 1's layout), and whether it beats
   the best baseline on its own setting by more than two combined standard errors. With
   ``comparison.tuning``, each baseline's numeric hyper-parameters are first searched the same way
   (the found objective's budget by default), and the comparison trains the tuned values.

Run folder (``output_dir``):
    resolved_recipe.yaml, run.json   the recipe as run, versions, seed, machine (``mpo.run_folder``)
    space.json                       the search space: kind, starting objective, dimension, normalisation
    search/generations.jsonl         per generation: best, mean, median, worst fitness, sigma, wall time
    search/es_state.npz              the strategy's state after the last finished generation (resume)
    search/members/gen_NNNN.json     every member's fitness, and the failures with where they happened
    search/objectives/gen_NNNN.json  the strategy's mean after each generation, as an objective file
    objective.json                   the answer (``mpo.load_objective``; ``objective: {file: ...}`` in recipes)
    fitness.png, landscape.png       the fitness curve; the answer's landscape beside the start's
    closest.json, learned.png        the known objective whose gradient field the answer's is closest to; a learned
                                     answer's g', psi', phi^-1' beside the known ones (``bench_mujoco.found``)
    tuning/<setting>/<row>/          with comparison.tuning: each baseline's coefficient search (a run folder)
    tuning.json                      each baseline's start and tuned values per setting, and its budget
    comparison/                      a bench run folder (table.md, plot.png, results.json, ...)
    table.md                         the comparison's table, the verdict (every setting compared: ``judge``)
                                     and every row's tuning budget
    DONE                             written last

Interrupted, the same command resumes: from the last finished generation (ending where an
uninterrupted search ends), then from the comparison's finished cells.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from mpo import distributed
from mpo.plots import plot_fitness
from mpo.recipe import load, start_run
from mpo.run_folder import RunFolder, write_json_atomic, write_text_atomic

from .discover_recipe import DiscoverRecipe, comparison_recipe, discovered_label, resolved
from .recipe import dataset_seed

FITNESS = "fitness: mean return of the member's agent"

log = logging.getLogger("bench_mujoco.discover")


def load_recipe(path, overrides=()) -> DiscoverRecipe:
    return load(path, list(overrides), kind="discover")


def answer_metadata(r: DiscoverRecipe, folder: RunFolder, generations: list[dict], search_s: float) -> dict:
    """Where an answer came from, carried inside its objective file, so that a copy of the file (as in
    recipes/discover/found/) stays traceable to its search when the run folder is gone."""
    run = json.loads(folder.file("run.json").read_text())
    machine = run.get("machine", {})
    return {"found_by": "mpo discover", "recipe": r.name, "setting": r.setting.name, "seed": r.seed,
            "dataset_seed": dataset_seed(r),
            "space": r.search.space, "init": r.search.init if r.search.space == "learned" else None,
            "generations": len(generations), "population": r.strategy.population,
            "search_s": round(search_s, 1),
            "final_mean_fitness": generations[-1]["mean"] if generations else None,
            "git_commit": run.get("git_commit"), "time_utc": run.get("time_utc"),
            "cpu": f"{machine.get('cpu_model')} {machine.get('cpu_family_model')}"}


def run(recipe: DiscoverRecipe | str | os.PathLike, overrides=(), source: str | None = None) -> Path:
    """Run (or resume) the search and comparison ``recipe`` describes; returns the run folder."""
    if not isinstance(recipe, DiscoverRecipe):
        source = source or str(recipe)
        recipe = load_recipe(recipe, overrides)
    r = resolved(recipe, source)
    writer = distributed.is_writer()  # with several processes, process 0 alone writes
    if r.strategy.population % distributed.process_count():
        from mpo.errors import ConfigError

        raise ConfigError(f"{source}: strategy.population: {r.strategy.population} members do not split over "
                          f"{distributed.process_count()} processes; choose a multiple of the process count")
    # process 0 starts the folder as every run command does (and logs a finished run); the others only look
    if writer:
        folder, started = start_run(r, "discover", source, processes=distributed.process_count())
    else:
        folder = RunFolder(r.output_dir)
        started = not folder.done
    if not started:
        return folder.path

    # 1-2. The setting's dataset, the starting agent, the space; then the search.
    if writer:
        p = prepare(r, source)  # builds missing datasets into the cache ...
    distributed.barrier("datasets")
    if not writer:
        p = prepare(r, source)  # ... which the other processes then read
    space = p.space
    if writer:
        folder.write_json("space.json", {"kind": space.kind, "start": space.base.to_dict(), "dim": space.dim,
                                         "start_description": space.describe(), "coefficients": list(space.names)})
    fitness = make_fitness(r, space, p.data, p.config, p.start, p.task, folder.path / "search" / "members")
    result = _search(r, space, fitness, folder.path / "search")
    search_s = sum(g["wall_s"] for g in result.generations)  # every session's, when resumed
    # The baselines' tuning searches (comparison.tuning) need every process, as the search did.
    tuned = tune_baselines(r, folder, source, writer) if r.comparison is not None else {}
    if not writer:
        return folder.path

    # 3. The answer: the strategy's mean.
    from mpo.objective_file import save_objective

    found = space.objective(result.mean)
    save_objective(found, folder.file("objective.json"), answer_metadata(r, folder, result.generations, search_s))
    plot_fitness(folder.file("fitness.png"), result.generations, r.name, FITNESS)
    plot_landscape({"start: " + space.describe(): space.base, "found: " + _short(space, result.mean): found},
                   p.start_logps, folder.file("landscape.png"))
    from .found import write_reading

    write_reading(folder.path, found, p)  # closest.json, learned.png: what was found, read on the training pairs

    # 4. The comparison, with fresh seeds, after the baselines' tuning (if asked for).
    verdict = None
    if r.comparison is not None:
        from .runner import run as bench_run

        bench = comparison_recipe(r, str(folder.file("objective.json").resolve()), str(folder.file("comparison")),
                                  {label: {s: v["tuned"] for s, v in by.items()} for label, by in tuned.items()})
        from .recipe import recipe_from_dict

        bench_dir = bench_run(recipe_from_dict(bench, f"{source}: comparison"), source=f"{source}: comparison")
        results = json.loads((bench_dir / "results.json").read_text())
        verdict = judge(results, r.setting.name, discovered_label(r))
        budget = budget_text(r, tuned)
        write_text_atomic(folder.file("table.md"),
                          (bench_dir / "table.md").read_text() + "\n" + verdict["text"] + "\n\n" + budget + "\n")
    folder.finish(generations=len(result.generations), search_s=round(search_s, 1), objective="objective.json",
                  found=space.describe(result.mean) if space.kind == "coefficients" else space.base.name,
                  verdict=None if verdict is None else {k: v for k, v in verdict.items() if k != "text"})
    return folder.path


def compare_recipe(recipe: DiscoverRecipe, objective_file, source: str | None = None) -> dict:
    """The bench recipe (as data) of ``mpo discover RECIPE --compare FILE``: step 4 alone for an
    objective file found before, the baselines at their written values, into
    ``<output_dir>-compare-<file stem>``. A recipe without a comparison, one asking for the baselines'
    tuning (which runs inside a whole discovery) and a missing or damaged file stop here."""
    from mpo.errors import ConfigError
    from mpo.objective_file import load_objective

    r = resolved(recipe, source)
    if r.comparison is None:
        raise ConfigError(f"{source}: comparison: --compare needs the recipe's comparison block (baselines, "
                          f"settings, agents); add one or use a recipe that has it")
    if r.comparison.tuning is not None:
        raise ConfigError(f"{source}: comparison.tuning: the baselines' tuning runs inside a whole discovery; "
                          f"--compare trains them as written: pass comparison.tuning=null, or run mpo discover "
                          f"without --compare")
    path = Path(objective_file).resolve()
    load_objective(path)
    return comparison_recipe(r, str(path), f"{r.output_dir}-compare-{path.stem}")


def compare(recipe: DiscoverRecipe | str | os.PathLike, objective_file, overrides=(), source: str | None = None) -> Path:
    """``mpo discover RECIPE --compare FILE``: an objective file found before (a shipped
    ``recipes/discover/found/`` one, or another run's ``objective.json``) retrained with the comparison's
    fresh seeds beside the recipe's baselines, as one bench run, and the verdict printed. Returns the
    bench run folder; an interrupted comparison resumes from its finished cells."""
    from .recipe import recipe_from_dict
    from .runner import run as bench_run

    if not isinstance(recipe, DiscoverRecipe):
        source = source or str(recipe)
        recipe = load_recipe(recipe, overrides)
    r = resolved(recipe, source)
    bench = compare_recipe(r, objective_file, source)
    what = f"{source}: comparison of {bench['objectives'][-1]['file']}"
    bench_dir = bench_run(recipe_from_dict(bench, what), source=what)
    results = json.loads((bench_dir / "results.json").read_text())
    print(judge(results, r.setting.name, discovered_label(r))["text"])
    return bench_dir


def tune_baselines(r: DiscoverRecipe, folder: RunFolder, source, writer: bool = True) -> dict:
    """``comparison.tuning``: one coefficient search per baseline row and tuned setting, each a
    discovery run of its own (resumable, under ``tuning/``); returns and writes ``tuning.json``:
    {label: {setting: {start, tuned, runs, last generation's mean fitness, folder}}}. Empty without
    tuning, and on processes other than the writer (which only take part in the searches)."""
    from mpo.objective_file import load_objective

    from .discover_recipe import recipe_from_dict, tuning_recipes

    out: dict = {}
    for label, setting, recipe in tuning_recipes(r, str(folder.path), source or "<recipe>"):
        where = f"{source}: comparison.tuning ({label} on {setting})"
        sub = recipe_from_dict(recipe, where)
        sub_dir = run(sub, source=where)
        if not writer:
            continue
        names = sub.search.coefficients
        found = load_objective(sub_dir / "objective.json")
        last = read_generations(sub_dir)[-1]
        out.setdefault(label, {})[setting] = {
            "start": {k: sub.search.objective.params.get(k) for k in names},
            "tuned": {k: found.params[k] for k in names},
            "runs": sub.strategy.population * sub.generations, "last_generation_mean_fitness": last.get("mean"),
            "folder": str(sub_dir.relative_to(folder.path))}
    if out and writer:
        folder.write_json("tuning.json", out)
    return out


def budget_text(r: DiscoverRecipe, tuned: dict) -> str:
    """What each row's hyper-parameters cost: the found objective's search and each baseline's tuning."""
    runs = r.strategy.population * r.generations
    lines = [f"Tuning budgets: the found objective, {runs} training runs of search on {r.setting.name}."]
    if not tuned:
        lines.append("The baselines were not tuned here (their values as written in the recipe).")
    for label, by in tuned.items():
        for setting, v in by.items():
            vals = ", ".join(f"{k} {v['start'][k]:.4g} -> {v['tuned'][k]:.4g}" for k in v["tuned"])
            lines.append(f"- {label} on {setting}: {v['runs']} training runs ({vals}).")
    untuned = [b.label for b in r.comparison.baselines if b.label not in tuned]
    kept = [label for label in untuned if r.comparison.tuning.coefficients.get(label) == []] if tuned else []
    if kept:
        lines.append(f"- Not tuned, as the recipe asks (comparison.tuning.coefficients lists none): {', '.join(kept)}.")
    if tuned and len(kept) < len(untuned):
        lines.append(f"- Not tuned (no numeric hyper-parameters): {', '.join(x for x in untuned if x not in kept)}.")
    return "\n".join(lines)


def prepare(r: DiscoverRecipe, source: str | None = None):
    """What every generation shares: the task, the setting's preference arrays (the bench's datasets,
    from its cache), the policy network, the starting agent (one, stacked), the training pairs'
    log-likelihoods under it (N, 2), and the search space."""
    from types import SimpleNamespace

    import jax.numpy as jnp

    from . import dataset as ds, offline
    from .runner import build_datasets
    from .tasks import get_task

    task = get_task(r.task, **r.task_params)
    setting = r.setting
    pool_dir = build_datasets(_dataset_view(r), task)[setting.pool]
    pool = ds.read_pool(pool_dir)
    data = ds.preference_arrays(pool, ds.read_labels(pool_dir, setting, r.dataset.judge_temperature))
    bad_params, config, _ = ds.load_agent(r.agents.bad)
    if r.training.init == "bad":
        start = offline.initial_params(config, 1, bad_params, r.seed)
    else:
        norm = offline.dataset_normalizer(pool["obs"], pool["length"])
        start = offline.initial_params(config, 1, "random", r.seed, normalizer=norm)
    start_logps = np.asarray(offline.reference_logps(start, {k: jnp.asarray(v) for k, v in data.items()}, config))[0]
    return SimpleNamespace(task=task, data=data, config=config, start=start, start_logps=start_logps,
                           space=_space(r, source, start_logps))


def _dataset_view(r: DiscoverRecipe):
    """The bench recipe fields ``build_datasets`` reads, for the search's setting only (the comparison,
    a bench run, builds or finds its other settings' pools when it starts)."""
    from types import SimpleNamespace

    return SimpleNamespace(settings=[r.setting], dataset=r.dataset, agents=r.agents, seed=r.seed, nthread=r.nthread)


def _space(r: DiscoverRecipe, source, start_logps):
    """The search space. A learned space's hidden units see normalised inputs, the norms read from the
    training pairs under the start where the recipe leaves them null: psi's and phi^-1's (``logp_norm``)
    the mean and standard deviation of the log-likelihoods; g's (``margin_norm``) shift 0 (log sigmoid
    bends at 0) and the root mean square of the start's margins. At trajectory scale both are thousands
    of nats; a unit scale would put every hidden unit of g at its clip (docs/discovery.md)."""
    from .discover_recipe import build_space

    norm = r.search.logp_norm
    if norm is None:
        norm = [float(np.mean(start_logps)), float(max(np.std(start_logps), 1e-3))]
    space = build_space(r.search, source or "<recipe>", norm)
    if space.kind != "learned" or r.search.margin_norm is not None:
        return space
    from .found import margins

    rms = float(np.sqrt(np.mean(margins(space.base, start_logps) ** 2)))
    return build_space(r.search, source or "<recipe>", norm, [0.0, max(rms, 1e-3)])


def _short(space, theta) -> str:
    return space.describe(theta) if space.kind == "coefficients" else f"{space.base.name}, mean of the search"


def member_stages(r: DiscoverRecipe, space):
    """(stages before the candidate's own, which every member shares; the candidate's stages)."""
    from . import offline

    plan = r.plan(space)
    first = next(i for i, (obj, _, _) in enumerate(plan) if obj is space.base)
    prefix = [offline.Stage(obj, ep, f"{j}-{obj.name}", lr) for j, (obj, ep, lr) in enumerate(plan[:first])]
    searched = [offline.Stage(obj, ep, f"{first + j}-{obj.name}", lr, space if obj is space.base else None)
                for j, (obj, ep, lr) in enumerate(plan[first:])]
    return prefix, searched


def train_members(r: DiscoverRecipe, space, data, config, start, population, keys, where: str, tick=None,
                  shared_key=None):
    """Train one agent per row of ``population`` (A, d) with shuffling keys ``keys`` (A, 2) uint32; the
    shared stages train once (on ``shared_key`` (1, 2), default ``keys[:1]``: with several processes,
    the population's first key, so that every process trains the same) and every agent starts from it. Returns (params
    stacked, the ids of agents whose training was not finite (their weights reset to the start's),
    metrics)."""
    from . import offline

    prefix, searched = member_stages(r, space)
    t = r.training
    optimizer = offline.OptimizerSettings(t.minibatch_size, t.learning_rate, t.max_grad_norm)
    tick = tick or (lambda n: None)
    init, done = start, 0
    if prefix:  # candidate-independent: one agent, then every member starts from it
        init, _ = offline.train_agents(data, prefix, config, start, optimizer, keys=keys[:1] if shared_key is None else shared_key, progress_fn=tick,
                                       where=f"{where}, shared stages")
        done = sum(s.epochs for s in prefix)
    A = population.shape[0]
    init = {k: np.repeat(v, A, 0) for k, v in init.items()}
    params, metrics = offline.train_agents(data, searched, config, init, optimizer, keys=keys, theta=population,
                                           progress_fn=lambda n: tick(done + n), where=where, on_non_finite="flag")
    params = {k: np.array(v) for k, v in params.items()}
    failed = sorted(int(a) for a in metrics["non_finite"])
    for a in failed:  # evaluate the start instead of NaN weights; the fitness is NaN anyway
        for k in params:
            params[k][a] = init[k][a]
    return params, failed, metrics


def agent_keys(keys_u32: np.ndarray, agents: int) -> np.ndarray:
    """(P, 2) member keys -> (P * agents, 2): member i's agents are rows i*agents .. i*agents + agents - 1,
    each with its own key split from the member's (partners that share a key share their agents' keys).
    With one agent per member, the member's key itself."""
    import jax

    if agents == 1:
        return keys_u32
    ks = jax.vmap(lambda k: jax.random.split(k, agents))(jax.random.wrap_key_data(keys_u32))
    return np.asarray(jax.random.key_data(ks), np.uint32).reshape(-1, keys_u32.shape[-1])


def common_keys(r: DiscoverRecipe, population: int) -> tuple[np.ndarray, int]:
    """``fitness.common_seeds``: the shuffling keys (every member the same) and the evaluation seed of
    the whole search, drawn once from the recipe's seed, apart from the ES's own key."""
    import jax

    k = jax.random.fold_in(jax.random.key(r.seed), 0x5EED)
    k = np.asarray(jax.random.key_data(k), np.uint32)
    return np.repeat(k[None], population, 0), int(k[0] % (2**31 - 1))


def make_fitness(r: DiscoverRecipe, space, data, config, start, task, members_dir: Path):
    """``fitness(population (P, d), keys (P,), generation) -> (P,)``: train ``fitness.agents`` agents per
    member, return the mean of their mean returns (NaN for a member one of whose agents diverged); the
    generation names its members' file. With ``fitness.common_seeds`` the keys passed in are replaced by
    the search's fixed ones."""
    import jax
    from tqdm import tqdm

    from .evaluate import evaluate_agents

    f = r.fitness
    prefix, searched = member_stages(r, space)
    epochs = sum(s.epochs for s in prefix + searched)

    def fitness(population, keys, g):
        everyone = np.asarray(population, np.float32)
        kall = np.asarray(jax.random.key_data(keys), np.uint32)
        eval_seed = int(kall[0, 0] % (2**31 - 1))  # the same starts for every member, on every process
        if f.common_seeds:
            kall, eval_seed = common_keys(r, everyone.shape[0])
        mine = distributed.member_slice(everyone.shape[0])  # all members with one process
        pop, kdata = everyone[mine], agent_keys(kall[mine], f.agents)
        P = pop.shape[0]
        bar = tqdm(total=epochs, unit="epoch", leave=False, position=1, desc=f"  generation {g}: {P * f.agents} agents",
                   disable=not distributed.is_writer())
        t0 = time.time()
        try:
            params, failed, metrics = train_members(r, space, data, config, start, np.repeat(pop, f.agents, 0), kdata,
                                                    f"generation {g}", tick=lambda n: bar.update(n - bar.n),
                                                    shared_key=kall[:1])
        finally:
            bar.close()
        train_s = time.time() - t0
        t1 = time.time()
        res = evaluate_agents(params, config, task, f.episodes, eval_seed, f.engine, f.deterministic,
                              f.episode_length, r.nthread, common_noise=True)
        fit = res["return"].reshape(P, f.agents, -1).mean((1, 2)).astype(np.float64)
        fit[sorted({a // f.agents for a in failed})] = np.nan
        fit = distributed.gather(fit)  # every member's, in member order, on every process
        if not distributed.is_writer():
            return fit
        write_json_atomic(members_dir / f"gen_{g:04d}.json", {
            "generation": g, "fitness": [None if not np.isfinite(x) else float(x) for x in fit],
            # this process's agents (member = agent // fitness.agents), offset to the population's numbering
            "non_finite": {str(int(a) + mine.start * f.agents): m for a, m in metrics["non_finite"].items()},
            "agents_per_member": f.agents, "processes": distributed.process_count(), "eval_seed": eval_seed,
            "train_s": round(train_s, 2), "eval_s": round(time.time() - t1, 2),
            "agents_per_minute": round(P * f.agents / (train_s / 60.0), 2)})
        for a in failed:
            log.warning("generation %d, member %d diverged (worst rank): %s", g, a // f.agents, metrics["non_finite"][str(a)])
        return fit

    return fitness


def _search(r: DiscoverRecipe, space, fitness, search_dir: Path):
    from mpo import es
    from mpo.objective_file import save_objective

    def on_generation(g, mean, stats):
        if distributed.is_writer():
            save_objective(space.objective(mean), search_dir / "objectives" / f"gen_{g:04d}.json")
            plot_fitness_safe(search_dir.parent, r.name)

    return es.search(fitness, space.x0, r.strategy, r.generations, seed=r.seed, folder=search_dir,
                     on_generation=on_generation)


def read_generations(run_dir) -> list[dict]:
    p = Path(run_dir) / "search" / "generations.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()] if p.exists() else []


def plot_fitness_safe(run_dir: Path, title) -> None:
    gens = read_generations(run_dir)
    if gens:
        plot_fitness(run_dir / "fitness.png", gens, title, FITNESS)


def plot_landscape(objectives: dict, logps: np.ndarray, path) -> Path:
    """Figure 5's gradient landscape of each objective over the range of the training pairs'
    log-likelihoods (under the starting agent), with the pairs drawn as points."""
    from mpo.landscape import plot_landscapes

    lo, hi = float(np.min(logps)), float(np.max(logps))
    pad = 0.05 * (hi - lo) + 1e-3
    rng = (lo - pad, hi + pad)
    ref = float(np.mean(logps))
    return plot_landscapes(objectives, path, rng, rng, 81, ref=ref, length=1000.0, progress=0.5,
                           pairs=(logps[:, 0], logps[:, 1]))


def judge(results: dict, setting: str, label: str) -> dict:
    """The thesis's finding, read from a comparison's cells: on ``setting`` (the one searched) does ``label``
    beat the best other row by more than two combined standard errors, or fall below it by more; and on
    every other setting compared (``other_settings``), is it no worse than the best by more than two
    (the goal's other half)? A search's setting left out of ``comparison.settings`` gets no verdict."""
    v = judge_setting(results, setting, label)
    if v is None:
        v = {"text": f"Not compared on {setting}, the setting searched (comparison.settings leaves it out): "
                     f"no verdict there.", "beats_best_baseline": None}
    compared = dict.fromkeys(c["setting"] for c in [*results["cells"], *results.get("diverged", ())])
    rest = {s: judge_setting(results, s, label) for s in compared if s != setting}
    rest = {s: x for s, x in rest.items() if x is not None}
    if rest:
        v["text"] += "".join(f"\n\n{x['text']}" for x in rest.values())
        v["other_settings"] = {s: {k: y for k, y in x.items() if k != "text"} for s, x in rest.items()}
    return v


def judge_setting(results: dict, setting: str, label: str) -> dict | None:
    """``label`` against the best other row on one setting (None: ``label`` was not trained there)."""
    cells = [c for c in results["cells"] if c["setting"] == setting]
    mine = next((c for c in cells if c["objective"] == label), None)
    if mine is None:
        why = next((d["reason"] for d in results.get("diverged", ()) if (d["objective"], d["setting"]) == (label, setting)), None)
        if why is None:
            return None
        # its training diverged: the bench recorded it instead of a return
        return {"text": f"On {setting}: {label} diverged in training, so it beats nothing: {why[:300]}",
                "beats_best_baseline": False, "worse_than_best_baseline": True, "diverged": True}
    others = [c for c in cells if c["objective"] != label]
    if not others:
        return {"text": f"No baseline on {setting} to compare with.", "beats_best_baseline": None}
    best = max(others, key=lambda c: c["mean"])
    se = float(np.hypot(mine["se"] or 0.0, best["se"] or 0.0))
    margin = mine["mean"] - best["mean"]
    wins, worse = bool(margin > 2 * se), bool(margin < -2 * se)
    reading = ("above it by more than" if wins else "below it by more than" if worse else "within")
    text = (f"On {setting}: {label} {mine['mean']:.0f} ± {mine['se'] or 0:.0f} against the best baseline, "
            f"{best['objective']}, {best['mean']:.0f} ± {best['se'] or 0:.0f} (over {mine['n_agents']} fresh agents each): "
            f"a difference of {margin:+.0f}, {reading} two combined standard errors ({2 * se:.0f}).")
    return {"text": text, "beats_best_baseline": wins, "worse_than_best_baseline": worse, "margin": margin,
            "two_se": 2 * se, "best_baseline": best["objective"],
            "discovered": {"mean": mine["mean"], "se": mine["se"]}, "baseline": {"mean": best["mean"], "se": best["se"]}}
