"""``mpo rl RECIPE`` for ``method: dnpg`` (``mpo.rl.runner`` dispatches here): chapter 2's checks on a
networked MDP, each a file in the run folder.

Run folder (``output_dir``, default runs/rl/<name>):
    resolved_recipe.yaml     the recipe with every default spelled out
    run.json                 versions, seed, argv, git commit, machine (``mpo.provenance``)
    network.json             the network: graph, sizes, kappa, gamma, Dobrushin matrix, rho(0)
    independence.json        Remark 3.1: kappa = 0 network against K single-agent NPG runs
    decay.json, decay.png    Proposition 4.6: measured Q and V decay with r against c psi^{r+1}, c' phi^{r+1}
    gap.json, gap.png        Theorem 5.1: optimality gap per iteration and radius, exact and sampled
    scaling.json, scaling.png  seconds per iteration against K, decentralized and centralized
    table.md                 every check's numbers as tables
    DONE                     written last

Each check writes its file when it finishes; running the same recipe again skips the checks whose
file exists (resume), and a folder holding a different recipe is refused.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

from mpo.provenance import run_info
from mpo.recipe import start_run
from mpo.run_folder import json_safe

from .recipe import NetworkSpec, RLRecipe, n_agents, resolved

log = logging.getLogger("mpo.rl")

CHECKS = ("independence", "decay", "gap", "scaling")


def make_network(n: NetworkSpec, n_agents_override: int | None = None, kappa: float | None = None):
    from . import networked as nw

    k = n_agents_override if n_agents_override is not None else n_agents(n)
    if n.graph == "ring" or n_agents_override is not None:
        graph = nw.ring(k)
    elif n.graph == "grid":
        graph = nw.grid(n.rows, n.cols)
    else:
        graph = nw.from_edges(n.agents, [tuple(e) for e in n.edges])
    return nw.make_networked_mdp(graph, n.n_states, n.n_actions, n.kappa if kappa is None else kappa, n.gamma,
                                 n.seed, n.concentration)


def run(recipe: RLRecipe, source: str | None = None) -> Path:
    """Chapter 2's checks the recipe names (``method: dnpg``); returns the run folder."""
    r = resolved(recipe)
    folder, started = start_run(r, "rl-dnpg", source)
    run_dir = folder.path
    if not started:
        return run_dir

    from tqdm import tqdm

    from . import checks, dnpg, networked as nw
    from .dnpg_report import write_report

    mdp = make_network(r.network)
    folder.write_json("network.json", json_safe({
        "graph": mdp.graph.name, "agents": mdp.n_agents, "n_states": mdp.n_states, "n_actions": mdp.n_actions,
        "kappa": mdp.kappa, "gamma": mdp.gamma, "dobrushin": nw.dobrushin_matrix(mdp), "rho_at_beta_0": nw.rho(mdp, 0.0),
        "assumption_4_1_at_beta_0": mdp.gamma * nw.rho(mdp, 0.0) < 1}))
    a, c = r.algorithm, r.checks
    w_radius = math.inf if a.w_radius is None else a.w_radius
    results = {}
    for name in CHECKS:
        spec = getattr(c, name)
        path = run_dir / f"{name}.json"
        if spec is None:
            continue
        if path.exists():
            results[name] = json.loads(path.read_text())
            continue
        if name == "independence":
            net = make_network(r.network, spec.agents, kappa=0.0)
            bar = tqdm(total=spec.iterations * (spec.agents + 1), desc="independence (kappa = 0)", unit="it")
            out = checks.independence(net, spec.iterations, a.eta, w_radius, progress_fn=bar.update)
        elif name == "decay":
            bar = tqdm(total=spec.iterations, desc=f"decay: Algorithm 1 at r = {spec.policy_radius}", unit="it")
            model = nw.GlobalModel(mdp)
            pc = dnpg.policy_class(mdp, spec.policy_radius, _cut(a.alphas, spec.policy_radius))
            theta, _ = checks.run_exact(model, pc, spec.iterations, a.eta, w_radius, progress_fn=bar.update)
            pc0 = dnpg.policy_class(mdp, 0)
            out = checks.decay(mdp, spec.radii, {"uniform": (pc0, dnpg.uniform_parameters(mdp, pc0)),
                                                 f"Algorithm 1 (r = {spec.policy_radius})": (pc, theta)})
        elif name == "gap":
            per_radius = spec.iterations + spec.sampled_iterations
            bar = tqdm(total=per_radius * len(spec.radii), desc="gap: Algorithm 1 per radius", unit="it")
            out = checks.gap(mdp, spec.radii, spec.iterations, a.eta, w_radius, spec.sampled_iterations, a.samples,
                             r.seed, a.alphas, progress_fn=bar.update)
            out["samples"] = a.samples
        else:
            bar = tqdm(total=spec.iterations * (len(spec.agents) + len(spec.exact_agents)) + 2 * len(spec.centralized_agents),
                       desc="scaling: seconds per iteration", unit="it")
            out = checks.scaling(lambda k: make_network(r.network, k), spec.agents, spec.radius, spec.iterations,
                                 spec.samples, a.eta, w_radius, r.seed, spec.exact_agents, spec.centralized_agents,
                                 spec.max_seconds, _cut(a.alphas, spec.radius), progress_fn=bar.update)
            out["machine"] = run_info()["machine"]
        bar.close()
        folder.write_json(path.name, json_safe(out))
        results[name] = json.loads(path.read_text())
        log.info("%s: wrote %s", name, path)
    write_report(run_dir, r, results)
    folder.finish(checks=list(results))
    return run_dir


def _cut(alphas, radius):
    return None if alphas is None else list(alphas)[: radius + 1]
