"""``mpo rl RECIPE`` for ``method: pmd_search``: chapter 4's mirror map for tabular PMD learned by OpenAI-ES
on a family of Grid-Worlds (section 3.1, L10470-10503), then evaluated on held-out configurations
(Figure 2's layout, L10633-10667).

1. Training family: ``pmd.train.count`` random configurations (``gridworld.random_config``, one shape
   so that they vmap together); each member of a generation runs exact-Q PMD (``learned_maps.pmd_learned``,
   float64) with its phi_theta for ``pmd.iterations`` steps on the configuration its key draws (antithetic
   partners share theirs), and its fitness is the value reached (``final``) or the mean value (``mean``).
2. The strategy is ``mpo.es``'s (the driver ``mpo discover`` and ``ampo_search`` use): Open-ES with the
   per-pair rank transform by default (Table 4), started at the negative entropy or l2.
3. The result is not the search's best fitness (selection-biased) but the evaluation: the learned map
   and the ``pmd.baselines`` at ``pmd.eta`` on ``pmd.test`` (held-out random configurations, mean ±
   standard error) and on each ``pmd.named`` configuration (Oh et al.'s, larger, unseen shapes), with
   V* beside them; the baselines again at every ``pmd.baseline_etas`` step on the held-out family,
   because with exact Q a larger step is simply better and a learned map can learn a step size.

Run folder (``output_dir``, default runs/rl/<name>):
    resolved_recipe.yaml, run.json       the recipe as run; versions, seed, machine
    search/generations.jsonl, es_state.npz, current_map.json, map.json, fitness.png
    values/<column>.json                 per map: mu . V^t for t = 0 .. T on every configuration of the column
    table.md, values.png, map.png        the tables; value curves on the held-out family; phi_theta against e^z and z
    DONE                                 written last
A rerun resumes (the search at its last generation, the evaluation at the first missing column).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from mpo.provenance import run_info
from mpo.recipe import start_run
from mpo.run_folder import json_safe, write_text_atomic
from mpo.statistics import mean_se

from mpo.plots import plot_fitness, pyplot, save
from .recipe import GridFamilySpec, RLRecipe, resolved, sgd_config


LEARNED = "learned"
HELD_OUT = "held-out"


def family(g: GridFamilySpec, gamma: float):
    from .gridworld import random_config, tabular_model

    return [tabular_model(random_config(s, shape=tuple(g.shape), n_objects=g.n_objects, n_walls=g.n_walls,
                                        gamma=gamma)) for s in range(g.first_seed, g.first_seed + g.count)]


class Backend(NamedTuple):
    """What differs between the two estimators: ``gae`` (the thesis's SGD PMD with GAE, learning phi^-1:
    ``pmd_sgd``) and ``exact`` (exact-Q tabular PMD, learning phi: ``learned_maps``)."""

    x0: np.ndarray  # the search's start
    fitness: Callable  # (training mdps) -> an mpo.es fitness
    learned: Callable  # (params, mdps, eta, seed) -> value curves (n, T + 1)
    named: Callable  # (omega-potential spec, mdps, eta, seed) -> value curves
    save: Callable  # (path, params, **provenance)
    load: Callable  # (path) -> params
    plot: Callable  # (path, params)
    to_map: Callable  # (search coordinates) -> the map they stand for (``pmd.rise``: scaled)


def backend(r: RLRecipe) -> Backend:
    p = r.pmd
    if p.estimator == "exact":
        from . import learned_maps as lm
        from .pmd_jax import run_pmd_batch

        etas = lambda eta: np.full(p.iterations, eta)  # noqa: E731
        return Backend(
            lm.theta0(p.init, p.hidden),
            lambda mdps: lm.fitness_fn(mdps, etas(p.eta), objective=p.objective, noise=p.noise),
            lambda th, mdps, eta, seed: lm.run_learned(th, mdps, etas(eta), noise=p.noise, seed=seed),
            lambda spec, mdps, eta, seed: run_pmd_batch(mdps, spec, etas(eta), noise=p.noise, seed=seed).value,
            lm.save_theta, lm.load_theta, plot_phi, lambda theta: theta)
    from . import pmd_sgd as ps

    cfg = sgd_config(p)

    def to_map(psi):  # a constant phi^-1 cannot be scaled: kept as it is (the table says so)
        import jax

        if p.rise is None:
            return psi
        with jax.enable_x64(True):
            scaled = np.asarray(ps.scaled_to_rise(np.asarray(psi, np.float64), p.rise))
        return scaled if np.isfinite(scaled).all() else np.asarray(psi, np.float64)

    return Backend(
        ps.psi0(p.init, p.hidden),
        lambda mdps: ps.fitness_fn(mdps, cfg, objective=p.objective, rise_to=p.rise),
        lambda psi, mdps, eta, seed: ps.run_batch(mdps, ps.learned_phi_inv, psi, cfg.replace(eta=eta), seed).value,
        lambda spec, mdps, eta, seed: ps.run_batch(mdps, lambda _: ps.named_phi_inv(spec), None, cfg.replace(eta=eta),
                                                   seed).value,
        ps.save_psi, ps.load_psi, plot_phi_inv, to_map)


def search(r: RLRecipe, folder: Path, b: Backend) -> np.ndarray:
    """Run (or resume) the search; returns the strategy's final mean (also ``search/map.json``)."""
    from mpo import es

    p = r.pmd
    provenance = {"train": dataclasses.asdict(p.train), "gamma": p.gamma, "iterations": p.iterations, "eta": p.eta,
                  "estimator": p.estimator, "sgd": dataclasses.asdict(sgd_config(p)) if p.estimator == "gae" else None,
                  "noise": p.noise, "objective": p.objective, "rise": p.rise, "strategy": dataclasses.asdict(p.strategy)}

    def on_generation(g, mean, stats):
        b.save(folder / "current_map.json", b.to_map(mean), generation=g + 1, **provenance)

    result = es.search(b.fitness(family(p.train, p.gamma)), b.x0, p.strategy, p.generations, seed=r.seed,
                       folder=folder, on_generation=on_generation)
    found = b.to_map(result.mean)
    b.save(folder / "map.json", found, generations=p.generations, **provenance)
    plot_fitness(folder / "fitness.png", result.generations, "map search on Grid-World", "fitness (value of PMD)")
    return np.asarray(found, np.float64)


def column_mdps(r: RLRecipe, column: str):
    from .gridworld import oh_config, tabular_model

    return family(r.pmd.test, r.pmd.gamma) if column == HELD_OUT else [tabular_model(oh_config(column, r.pmd.gamma))]


def evaluate_column(r: RLRecipe, column: str, params, b: Backend) -> dict:
    """Value curves of the learned map and every baseline (at eta, and on the held-out family at every
    baseline eta too) on one column; every map meets the same samples or Q errors (seed + 1: not the
    search's). The learned map's run at eta comes first."""
    from .tabular import value_iteration

    p = r.pmd
    mdps = column_mdps(r, column)
    etas = [p.eta] + ([e for e in p.baseline_etas if e != p.eta] if column == HELD_OUT else [])
    out = {"column": column, "configurations": len(mdps), "v_star": [float(mdp.mu @ value_iteration(mdp)[0]) for mdp in mdps],
           "runs": [{"map": LEARNED, "eta": p.eta, "values": np.asarray(b.learned(params, mdps, p.eta, r.seed + 1)).tolist()}]}
    for spec in p.baselines:
        for eta in etas:
            out["runs"].append({"map": map_label(spec), "eta": eta,
                                "values": np.asarray(b.named(spec, mdps, eta, r.seed + 1)).tolist()})
    for eta in etas[1:]:
        out["runs"].append({"map": LEARNED, "eta": eta, "values": np.asarray(b.learned(params, mdps, eta, r.seed + 1)).tolist()})
    return out


def map_label(spec) -> str:
    from .ampo_run import map_name

    return map_name(spec)


def run(recipe: RLRecipe, source: str | None = None) -> Path:
    from tqdm import tqdm

    r = resolved(recipe)
    folder, started = start_run(r, "rl-pmd-search", source)
    if not started:
        return folder.path
    b = backend(r)
    where = folder.path / "search"
    if r.pmd.map_file is not None:  # a map found elsewhere, evaluated in this recipe's setting
        params = b.load(r.pmd.map_file)
    else:
        params = b.load(where / "map.json") if (where / "map.json").exists() else search(r, where, b)
    columns = [HELD_OUT] + list(r.pmd.named)
    results = []
    for column in tqdm(columns, desc="pmd: evaluation columns", unit="column"):
        path = folder.path / "values" / f"{column}.json"
        if not path.exists():
            folder.write_json(f"values/{column}.json", json_safe(evaluate_column(r, column, params, b)))
        results.append(json.loads(path.read_text()))
    history = where / "generations.jsonl"  # absent with map_file: no search in this run
    gens = [json.loads(x) for x in history.read_text().splitlines() if x.strip()] if history.exists() else []
    write_text_atomic(folder.path / "table.md", table(r, results, gens, params))
    plot_values(folder.path / "values.png", r, results[0])
    b.plot(folder.path / "map.png", params)
    folder.write_json("run.json", run_info(kind="rl-pmd-search", recipe=source, seed=r.seed, status="done"))
    folder.finish(columns=columns)
    return folder.path


def _cell(values: np.ndarray) -> str:
    final = values[:, -1]
    mean, se = mean_se(final)
    return f"{mean:.3f}" if final.size == 1 else f"{mean:.3f} ± {se:.3f}"


def table(r: RLRecipe, results: list[dict], gens: list[dict], params=None) -> str:
    p = r.pmd
    held = results[0]
    name = {HELD_OUT: f"held-out random ({held['configurations']}, {'x'.join(map(str, p.test.shape))})"}
    cols = [name.get(x["column"], x["column"]) for x in results]
    q = ("SGD (GAE-estimated Q)" if p.estimator == "gae" else
         "exact-Q" if p.noise == 0 else f"estimated-Q (Q + {p.noise:g} U[-1, 1])")
    lines = [f"**{r.name}: final value mu . V^{p.iterations} of {q} PMD at eta {p.eta:g} from the uniform policy "
             f"(held-out random: mean ± standard error over configurations)**", "",
             "| map | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    maps = [x["map"] for x in held["runs"] if x["eta"] == p.eta]
    for m in maps:
        cells = [_cell(np.asarray(next(x for x in res["runs"] if x["map"] == m and x["eta"] == p.eta)["values"]))
                 for res in results]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines.append("| V* | " + " | ".join(_cell(np.asarray(res["v_star"])[:, None]) for res in results) + " |")
    learned = np.asarray(held["runs"][0]["values"])[:, -1]
    lines += ["", "Paired over the held-out configurations (learned minus baseline, final value):", ""]
    for x in held["runs"][1:]:
        if x["eta"] == p.eta:
            d = learned - np.asarray(x["values"])[:, -1]
            mean, se = mean_se(d)
            lines.append(f"- {x['map']}: {mean:+.3f} ± {se:.3f}, learned higher on {int((d > 0).sum())} of {d.size}")
    sweep = sorted({x["eta"] for x in held["runs"]})
    if len(sweep) > 1:
        lines += ["", f"Every map at other step sizes ({name[HELD_OUT]}; the learned map was searched at eta {p.eta:g}): "
                      "a larger step is often better, and a learned map can learn a larger effective step", "",
                  "| map | " + " | ".join(f"eta {e:g}" for e in sweep) + " |", "|---|" + "---:|" * len(sweep)]
        for m in maps:
            by_eta = {x["eta"]: x for x in held["runs"] if x["map"] == m}
            lines.append(f"| {m} | " + " | ".join(_cell(np.asarray(by_eta[e]["values"])) if e in by_eta else ""
                                                  for e in sweep) + " |")
    s = p.strategy
    if p.map_file is not None:
        lines += ["", f"The learned map is {p.map_file}, found elsewhere: no search in this run"]
    elif gens:
        lines += ["", f"Search: {s.name} ({s.shaping}), population {s.population}, sigma {s.sigma:g}, {len(gens)} generations "
                      f"on {p.train.count} random {'x'.join(map(str, p.train.shape))} configurations from {p.init}"
                      + (f", every member's phi^-1 scaled to rise {p.rise:g}" if p.rise is not None else "") + "; fitness "
                      f"({p.objective}) mean {gens[0]['mean']:.3f} in the first generation, {gens[-1]['mean']:.3f} in the last; "
                      f"{sum(g['wall_s'] for g in gens):.0f} s"]
    if p.estimator == "gae" and params is not None:
        from .pmd_sgd import rise

        spread = rise(params)
        lines += ["", f"The learned phi^-1 rises by {spread:.3g} from p = 0.001 to 1 (negative entropy 6.91, l2 0.999)"
                  + (": it is constant there, so its Bregman term is 0 and PMD ascends the surrogate with no "
                     "proximal term; what was learned is a step size, not a mirror map" if abs(spread) < 1e-6 else "")]
    return "\n".join(lines) + "\n"


def plot_values(path: Path, r: RLRecipe, held: dict) -> None:
    """mu . V^t against t on the held-out family, mean ± standard error, per map at the searched eta."""
    plt = pyplot()
    if plt is None:
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    for x in held["runs"]:
        if x["eta"] != r.pmd.eta:
            continue
        v = np.asarray(x["values"])
        mean, se = mean_se(v, axis=0)  # one seed: no band
        (line,) = ax.plot(np.arange(v.shape[1]), mean, lw=1.2, label=x["map"])
        ax.fill_between(np.arange(v.shape[1]), mean - se, mean + se, color=line.get_color(), alpha=0.2, lw=0)
    ax.axhline(np.mean(held["v_star"]), color="k", ls=":", lw=1, label="V*")
    ax.set_xlabel("PMD iteration t")
    ax.set_ylabel("mu . V^t")
    ax.set_title(f"held-out configurations ({held['configurations']}), eta {r.pmd.eta:g}")
    ax.legend(fontsize=7)
    save(fig, path)


def plot_phi(path: Path, theta) -> None:
    """The learned phi_theta beside the negative entropy's e^z and l2's z."""
    import jax

    from . import learned_maps as lm

    z = np.linspace(-6.0, 2.0, 400)
    with jax.enable_x64(True):
        learned = np.asarray(lm.phi(jax.numpy.asarray(theta), jax.numpy.asarray(z)))
    _plot_map(path, z, learned, "phi_theta", [(np.exp(z), "k--", "e^z"), (z, "k:", "z")], "z", "phi(z)", (-1.0, 4.0))


def plot_phi_inv(path: Path, psi) -> None:
    """The learned phi^-1 beside the negative entropy's log p and l2's p, on probabilities."""
    import jax

    from .pmd_sgd import learned_phi_inv

    p = np.linspace(1e-3, 1.0, 400)
    with jax.enable_x64(True):
        learned = np.asarray(learned_phi_inv(jax.numpy.asarray(psi))(jax.numpy.asarray(p), jax.numpy.log(p)))
    _plot_map(path, p, learned, "phi^-1", [(np.log(p), "k--", "log p"), (p, "k:", "p")], "p", "phi^-1(p)")


def _plot_map(path: Path, x, learned, name: str, named, xlabel: str, ylabel: str, ylim=None) -> None:
    """A learned map's curve beside the negative entropy's and l2's (``named``: (y, style, formula))."""
    plt = pyplot()
    if plt is None:
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(x, learned, lw=1.5, label=f"learned {name}")
    for (y, style, formula), which in zip(named, ("negative entropy", "l2")):
        ax.plot(x, y, style, lw=1, label=f"{which}: {formula}")
    if ylim is not None:
        ax.set_ylim(*ylim)
        ax.axhline(0.0, color="grey", lw=0.5)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)
    save(fig, path)
