"""``mpo rl RECIPE`` for ``method: ampo_search``: chapter 4's mirror maps for AMPO learned by an
evolution strategy (section 3.2, L10509-10592), then evaluated in Table 1's layout (L10683-10691).

For each environment of ``search.envs``:

1. the search space is the piecewise-linear phi_psi (``mpo.rl.piecewise_map``) in coordinates
   theta = log psi, starting from the thesis's approximation of the negative entropy;
2. the strategy (``mpo.es``, the one driver ``mpo discover`` uses; sep-CMA-ES by default, Table 4)
   proposes a population each generation; a member's fitness is the mean return over the last
   ``ampo.final_fraction`` of the updates of ``seeds_per_member`` AMPO runs with its map (the inner
   run is ``mpo.rl.ampo.make_train``, unchanged: the member's psi enters as a traced argument, so the
   whole population is one vmapped, jitted program, compiled once);
3. all members of a generation share their training seeds (common random numbers: the ranking then
   compares maps, not seeds), drawn fresh each generation from the driver's key;
4. a member whose runs end no episode in the final window (NaN) ranks last and is counted; the
   search goes on.

The search's own best fitness is selection-biased and is not the result. The result is the
evaluation: every learned map, as a row ``learned-<env>``, and the ``ampo.rows`` baselines, each run
on every ``ampo.envs`` with ``ampo.seeds`` fresh seeds (split from ``seed + 1``; the search's keys come
from ``seed``), through ``ampo_run.run_pair`` as ``method: ampo`` runs them.

Run folder (``output_dir``, default runs/rl/<name>):
    resolved_recipe.yaml, run.json          the recipe as run; versions, seed, machine
    search/<env>/generations.jsonl          per generation: best, mean, median, worst, sigma, non-finite, seconds
    search/<env>/es_state.npz               the strategy's state (resume; never a pickle)
    search/<env>/current_map.json           the strategy's mean after each generation, as a map file
    search/<env>/map.json                   the found map (written when the search ends)
    search/<env>/fitness.png                the fitness curve
    curves/<env>/<row>.json, table.md       the evaluation (Table 1's layout: rows = maps, columns = envs)
    figure1_<env>.png, maps.png             learning curves; the learned phi_psi against the start
    DONE                                    written last

A rerun resumes: a search at its last checkpointed generation, the evaluation at the first missing
(environment, row).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path

from mpo.provenance import run_info
from mpo.recipe import start_run
from mpo.run_folder import json_safe, write_text_atomic

from mpo.plots import plot_fitness, pyplot, save
from .recipe import AMPORowSpec, RLRecipe, learned_row_name, resolved, search_config

log = logging.getLogger("mpo.rl")


def make_fitness(cfg, seeds_per_member: int, final_fraction: float):
    """``fitness(population (P, n) of log psi, keys (P,)) -> (P,)``: one jitted program for the whole
    population; every member trains on the seeds split from ``keys[0]`` (common random numbers)."""
    import jax
    import jax.numpy as jnp

    from .ampo import make_train
    from .piecewise_map import psi_of

    train = make_train(cfg)
    window = max(1, int(math.ceil(final_fraction * cfg.num_updates)))

    def member(theta, seeds):
        curves = jax.vmap(lambda k: train(k, psi_of(theta)))(seeds)
        return jnp.nanmean(curves["episode_return"][:, -window:])  # NaN only if no episode ended

    population_fitness = jax.jit(jax.vmap(member, in_axes=(0, None)))

    def fitness(population, keys, generation=0):  # generation: unused (the keys carry the randomness)
        return population_fitness(population, jax.random.split(keys[0], seeds_per_member))

    return fitness


def search_map(r: RLRecipe, env: str, folder: Path, writer: bool = True):
    """Run (or resume) the search on ``env`` in ``folder``; returns the found psi and the statistics."""
    import numpy as np

    from mpo import es

    from .piecewise_map import initial_psi, psi_of, save_map, theta_of

    s = r.search
    cfg = search_config(r.ampo, s, env)
    provenance = {"learned_on": env, "eta": s.eta, "strategy": dataclasses.asdict(s.strategy),
                  "inner_run": json_safe(vars(cfg)), "seeds_per_member": s.seeds_per_member}

    def on_generation(g, mean, stats):
        if writer:
            save_map(folder / "current_map.json", psi_of(np.asarray(mean, np.float64)), generation=g + 1,
                     **provenance)

    result = es.search(make_fitness(cfg, s.seeds_per_member, r.ampo.final_fraction),
                       theta_of(initial_psi(s.pieces, s.scale)), s.strategy, s.generations, seed=r.seed,
                       folder=folder, on_generation=on_generation, writer=writer)
    psi = psi_of(np.asarray(result.mean, np.float64))
    if writer:
        save_map(folder / "map.json", psi, generations=s.generations, **provenance)
        plot_fitness(folder / "fitness.png", result.generations, f"map search on {env}", "fitness (final return)")
    return psi, result.generations


def rows_of(r: RLRecipe, folder: Path) -> list[AMPORowSpec]:
    """The evaluation's rows: one per learned map (its file), then the recipe's baselines."""
    learned = [AMPORowSpec(learned_row_name(env), mirror_map={"file": str(folder / "search" / env / "map.json")},
                           eta=r.search.eta) for env in r.search.envs]
    return learned + list(r.ampo.rows)


def run(recipe: RLRecipe, source: str | None = None) -> Path:
    from .ampo_run import evaluate, plot_curves, table

    r = resolved(recipe)
    folder, started = start_run(r, "rl-ampo-search", source)
    if not started:
        return folder.path
    searches = {}
    for env in r.search.envs:
        where = folder.path / "search" / env
        if not (where / "map.json").exists():
            log.info("searching a mirror map on %s (%d generations of %d)", env, r.search.generations,
                     r.search.strategy.population)
            search_map(r, env, where)
        searches[env] = [json.loads(x) for x in (where / "generations.jsonl").read_text().splitlines() if x.strip()]
    rows = rows_of(r, folder.path)
    results = evaluate(folder, r, r.ampo.envs, rows, r.seed + 1)
    write_text_atomic(folder.path / "table.md", table(r, results) + search_table(r, searches))
    plot_curves(folder.path, r, results)
    plot_maps(folder.path / "maps.png", r, folder.path)
    folder.write_json("run.json", run_info(kind="rl-ampo-search", recipe=source, seed=r.seed, status="done"))
    folder.finish(searches=list(searches), rows=[row.name for row in rows])
    return folder.path


def search_table(r: RLRecipe, searches: dict[str, list[dict]]) -> str:
    s = r.search
    lines = ["", f"**Searches** ({s.strategy.name}, population {s.strategy.population}, sigma {s.strategy.sigma:g} "
                 f"in log psi, {s.pieces} pieces, eta {s.eta:g}, {s.seeds_per_member} seed(s) per member; the best "
                 f"fitness is selection-biased, the table above is the result)", "",
             "| learned on | generations | mean fitness, first | mean fitness, last | best fitness, last | "
             "non-finite members | seconds |", "|---|---:|---:|---:|---:|---:|---:|"]
    for env, gens in searches.items():
        first, last = gens[0], gens[-1]
        fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
        lines.append(f"| {env} | {len(gens)} | {fmt(first['mean'])} | {fmt(last['mean'])} | {fmt(last['best'])} | "
                     f"{sum(g['non_finite'] for g in gens)} | {sum(g['wall_s'] for g in gens):.0f} |")
    return "\n".join(lines) + "\n"


def plot_maps(path: Path, r: RLRecipe, run_dir: Path) -> None:
    """phi_psi of every learned map beside the start (the negative entropy's approximation) and the
    negative entropy itself (shifted to share the start's phi^-1(1)), on a log scale of probability."""
    plt = pyplot()
    if plt is None:
        return
    import numpy as np

    from .piecewise_map import PiecewiseLinearPotential, initial_psi, load_map

    start = PiecewiseLinearPotential(initial_psi(r.search.pieces, r.search.scale))
    p = np.linspace(1e-3, 1.0, 400)
    fig, ax = plt.subplots(figsize=(6, 4))
    top = float(start.phi_inv(np.asarray([1.0]))[0])
    ax.plot(np.log(p) + top, p, "k:", lw=1, label="negative entropy (shifted)")
    ax.plot(start.phi_inv(p), p, "k--", lw=1, label="start (thesis's init)")
    for env in r.search.envs:
        pot = PiecewiseLinearPotential(load_map(run_dir / "search" / env / "map.json"))
        ax.plot(pot.phi_inv(p), p, lw=1.5, label=f"learned on {env}")
    ax.set_xlabel("x")
    ax.set_ylabel("phi(x)")
    ax.set_title("learned omega-potentials phi_psi")
    ax.legend(fontsize=7)
    save(fig, path)
