"""Reading what a search found, on the pairs it was found on (``mpo discover`` writes both for a learned
space; ``python -m bench_mujoco.found RUN_DIR`` writes them for any finished search):

* ``learned.png``: the slopes of the found g, psi and phi^-1 over the training pairs' margins and
  log-likelihoods (under the starting agent), beside the known objectives' functions: psi' is the weight
  of the SFT term, phi^-1' how a log-likelihood enters the margin, g' how strongly a pair with margin x
  is still pushed. A g' that stays above 0 for x > 0 keeps optimising pairs that are already ordered
  (LPO's identity g), one that falls to 0 stops there (log sigmoid, SLiC's hinge).
* ``closest.json``: the cosine similarity between the found objective's gradient field and each known
  objective's, over the training pairs: the gradient (d loss / d lw, d loss / d ll) of every pair stacked
  into one vector (Adam is blind to its overall scale, so the direction is what tells objectives apart);
  for a learned 1S-MPO answer also ``slopes``, learned.png's slopes summarised over the pairs, the
  found's and the start's (``benchmarks/null_search.py`` says which of them a search without any
  signal would have reached as well).

Slopes are in the units of the start's log-likelihoods (nats), from central differences in float64.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import mpo

# The known one-stage objectives read at the start's log-likelihoods (a two-step class's field depends on
# its SFT reference, which a search's start has not met yet), in their 1S-MPO form
# -(psi(lw) + lam g(phi^-1(lw) - phi^-1(ll))): (psi', phi^-1', g as a function of the margin).
KNOWN = {
    "ORPO (lam 0.1)": mpo.objective("orpo", lam=0.1),
    "CPO (alpha 1, beta 0.1)": mpo.objective("cpo", alpha=1.0, beta=0.1),
    "SLiC-HF (lam 0.1, delta 1)": mpo.objective("slic", lam=0.1, delta=1.0),
    "LPO (lam 1)": mpo.objective("lpo", lam=1.0),
    "SFT": mpo.objective("sft"),
}
G_SLOPES = {  # g'(x) of the known objectives' links, for the g panel
    "log sigmoid (DPO, ORPO, CPO)": lambda x: 1.0 / (1.0 + np.exp(np.clip(x, -700, 700))),
    "hinge, delta 1 (SLiC-HF)": lambda x: (x < 1.0).astype(float),
    "identity (LPO)": lambda x: np.ones_like(x),
}


def _slope(f, x, h):
    return (f(x + h) - f(x - h)) / (2.0 * h)


def _step(x) -> float:
    """The central differences' step for inputs like ``x``: a thousandth of their spread, at least 1e-3."""
    return 1e-3 * max(float(np.std(x)), 1.0)


def gradient_field(obj: mpo.Objective, logps: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(N, 2) d loss / d (lw, ll) of each pair at ``logps`` (central differences, float64)."""
    lw, ll = (np.asarray(logps[:, i], np.float64) for i in (0, 1))
    nw, nl = (np.asarray(lengths[:, i], np.float64) for i in (0, 1))
    h = _step(logps)

    def loss(a, b):
        return np.asarray(obj(mpo.PairBatch(a, b, len_chosen=nw, len_rejected=nl)), np.float64)

    return np.stack([(loss(lw + h, ll) - loss(lw - h, ll)) / (2 * h), (loss(lw, ll + h) - loss(lw, ll - h)) / (2 * h)], 1)


def closest(found: mpo.Objective, logps: np.ndarray, lengths: np.ndarray, others: dict | None = None) -> dict:
    """{label: cosine similarity of the gradient fields}, the found objective's start included if given."""
    g = gradient_field(found, logps, lengths).ravel()
    out = {}
    for label, obj in (others or KNOWN).items():
        o = gradient_field(obj, logps, lengths).ravel()
        denom = np.linalg.norm(g) * np.linalg.norm(o)
        out[label] = float(g @ o / denom) if denom > 0 else None
    return dict(sorted(out.items(), key=lambda kv: -(kv[1] if kv[1] is not None else -2)))


def margins(obj: mpo.Objective, logps: np.ndarray) -> np.ndarray:
    """What g reads on each pair (N, 2) under ``obj`` (mpo_1s: phi^-1(lw) - phi^-1(ll);
    ta_mpo: beta times that, minus gamma; mpo_2s: beta times that, the reference's terms left out: they
    are the same agent's at the stage's start, so this is the scale the margins can grow to)."""
    p = obj.params
    u, sq = p["phi_inv"], p.get("squash_density", False)
    lw, ll = np.asarray(logps[:, 0], np.float64), np.asarray(logps[:, 1], np.float64)
    d = np.asarray(u(np, lw, sq) - u(np, ll, sq), np.float64)
    if obj.name == "ta_mpo":
        return p["beta"] * d - p["gamma"]
    return p["beta"] * d if obj.name == "mpo_2s" else d


def slopes(found: mpo.Objective, logps: np.ndarray) -> dict:
    """The found 1S-MPO functions' slopes summarised over the training pairs (what ``learned.png`` draws,
    as numbers): g' at each pair's margin (``margins``), on ordered pairs (margin > 0; the start's log
    sigmoid gives them about 0: does the answer keep optimising there?) and misordered ones; psi' and
    phi^-1' at each of the pairs' log-likelihoods under the start (``logps`` (N, 2), nats)."""
    p, sq = found.params, found.params.get("squash_density", False)
    m = margins(found, logps)
    hm = _step(m)
    g_slope = _slope(lambda x: np.asarray(p["g"](np, x), np.float64), m, hm)
    ls = np.concatenate([np.asarray(logps[:, 0], np.float64), np.asarray(logps[:, 1], np.float64)])
    h = _step(ls)
    psi, phi = (_slope(lambda x, f=p[k]: np.asarray(f(np, x, sq), np.float64), ls, h) for k in ("psi", "phi_inv"))

    def q(x, *probs):
        return [float(np.quantile(x, pr)) for pr in probs] if x.size else [None] * len(probs)

    ordered, misordered = g_slope[m > 0], g_slope[m < 0]
    return {"pairs": int(len(m)), "ordered_pairs": int(ordered.size),
            "g_ordered": dict(zip(("p5", "median", "p95"), q(ordered, 0.05, 0.5, 0.95))),
            "g_misordered": dict(zip(("lowest", "median"), q(misordered, 0.0, 0.5))),
            "psi": dict(zip(("p5", "median", "p95"), q(psi, 0.05, 0.5, 0.95))),
            "phi_inv": {"median_below_0": q(phi[ls < 0], 0.5)[0], "median_above_0": q(phi[ls > 0], 0.5)[0]}}


def plot_learned(found: mpo.Objective, start: mpo.Objective, logps: np.ndarray, path) -> Path | None:
    """The three slope panels (see the module doc) for an objective of the 1S-MPO class."""
    from mpo.plots import pyplot, save

    plt = pyplot()
    if plt is None:
        return None
    lw, ll = logps[:, 0], logps[:, 1]
    span = np.linspace(float(logps.min()), float(logps.max()), 400)
    h = _step(logps)
    sq = found.params.get("squash_density", False)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, part, what in ((axes[0], "psi", "psi'(l): the SFT term's weight"),
                           (axes[1], "phi_inv", "phi^-1'(l): how l enters the margin")):
        for label, obj, style in (("found", found, "-"), ("start", start, "--")):
            f = obj.params[part]
            ax.plot(span, _slope(lambda x: np.asarray(f(np, x, sq), np.float64), span, h), style, label=label)
        ax.axhline(1.0, color="k", lw=0.6, ls=":", label="log (ORPO's psi, DPO's phi^-1)")
        ax.plot(np.concatenate([lw, ll]), np.zeros(2 * len(lw)), "|", color="0.5", ms=6, label="training pairs")
        ax.set_xlabel("log-likelihood l (nats, start agent)")
        ax.set_title(what, fontsize=9)
    read = {"found": margins(found, logps), "start": margins(start, logps)}
    xs = np.linspace(float(min(m.min() for m in read.values())), float(max(m.max() for m in read.values())), 400)
    hm = _step(read["found"])
    ax = axes[2]
    for label, obj, style in (("found", found, "-"), ("start", start, "--")):
        g = obj.params["g"]
        ax.plot(xs, _slope(lambda x: np.asarray(g(np, x), np.float64), xs, hm), style, label=label)
    for label, slope in G_SLOPES.items():
        ax.plot(xs, slope(xs), ":", lw=1, label=label)
    ax.plot(read["found"], np.zeros_like(read["found"]), "|", color="0.5", ms=6, label="pairs (found's margins)")
    ax.set_xlabel("margin x = phi^-1(lw) - phi^-1(ll)")
    ax.set_title("g'(x): how hard a pair with margin x is pushed", fontsize=9)
    for ax in axes:
        ax.legend(fontsize=6)
    return save(fig, path)


def answer_point(path, space):
    """(objective, flat parameters) of an answer file of a learned search of ``space`` (a search's
    ``mpo.search_space.SearchSpace``): its flat parameters must have the space's dimension and its learned
    functions the space's input normalisation (the same start, read on the same pairs), else a
    ``ConfigError`` names the file and the fix."""
    from mpo.errors import ConfigError
    from mpo.learned_objective import flat_params

    obj = mpo.load_objective(path)
    try:
        theta = flat_params(obj)
    except ConfigError:
        raise ConfigError(f"{path}: {obj.name} has no learned part; expected an answer of a learned space") from None
    base = space.base
    same = theta.size == space.dim and obj.name == base.name and all(
        np.isclose(obj.params[k].shift, base.params[k].shift, rtol=1e-5) and np.isclose(obj.params[k].scale, base.params[k].scale, rtol=1e-5)
        for k in ("g", "psi", "phi_inv") if hasattr(base.params.get(k), "shift"))
    if not same:
        raise ConfigError(f"{path}: not an answer of this recipe's space ({obj.name}, {theta.size} coordinates and its input "
                          f"norms, against {base.name}, {space.dim} and the recipe's): pass the recipe it was searched with "
                          f"(and its dataset overrides)")
    return obj, theta


def write_reading(run_dir, found: mpo.Objective, prepared) -> dict:
    """closest.json and, for a learned 1S-MPO answer, learned.png, in ``run_dir``; ``prepared`` is what
    ``discover.prepare`` returned (the pairs, their lengths and log-likelihoods under the start)."""
    from mpo.run_folder import write_json_atomic

    run_dir, p = Path(run_dir), prepared
    if found.needs_reference or found.needs_progress:  # its field depends on a reference or a schedule
        out = {"closest": None, "note": f"not computed: {found.name} reads a reference policy or the training's "
                                        "progress, which the search's start has not met"}
        write_json_atomic(run_dir / "closest.json", out)
        return out
    lengths = np.stack([p.data["len_c"], p.data["len_r"]], 1)
    others = {**KNOWN, **({} if p.space.base.needs_reference or p.space.base.needs_progress
                          else {"the search's start": p.space.base})}
    out = {"closest": closest(found, p.start_logps, lengths, others),
           "pairs": int(len(p.start_logps)),
           "note": "cosine similarity of the gradient fields over the training pairs at the start agent's log-likelihoods"}
    learned_1s = p.space.kind == "learned" and found.name == "mpo_1s"
    if learned_1s:  # learned.png's slopes as numbers (benchmarks/null_search.py places them in a pure-noise control)
        out["slopes"] = {"found": slopes(found, p.start_logps), "start": slopes(p.space.base, p.start_logps)}
    write_json_atomic(run_dir / "closest.json", out)
    if learned_1s:
        plot_learned(found, p.space.base, p.start_logps, run_dir / "learned.png")
    return out


def read_run(run_dir) -> dict:
    """``write_reading`` for a finished search's run folder."""
    import yaml

    from .discover import prepare
    from .discover_recipe import recipe_from_dict

    run_dir = Path(run_dir)
    source = str(run_dir / "resolved_recipe.yaml")
    r = recipe_from_dict(yaml.safe_load(Path(source).read_text()), source)
    return write_reading(run_dir, mpo.load_objective(run_dir / "objective.json"), prepare(r, source))


def main(argv) -> int:
    from mpo.errors import MPOError

    from .xla_cpu import pin_xla_cpu

    if not argv:
        print("usage: python -m bench_mujoco.found RUN_DIR [RUN_DIR ...]  (finished mpo discover run folders)",
              file=sys.stderr)
        return 2
    pin_xla_cpu()
    for d in argv:
        if not (Path(d) / "objective.json").is_file() or not (Path(d) / "resolved_recipe.yaml").is_file():
            print(f"{d}: not a finished search's run folder (it needs objective.json and resolved_recipe.yaml, "
                  "which mpo discover writes)", file=sys.stderr)
            return 2
        try:
            print(d, json.dumps(read_run(d)["closest"]))
        except MPOError as e:
            print(f"{d}: {e}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
