"""A pure-noise control for a discovery search: what would the search have found if the fitness said
nothing about the candidates?

The recipe's own search (its space, start, strategy and generations, through ``mpo.es.search``) is run
``--searches`` times with every member's fitness replaced by an independent standard normal draw. Under
Open-ES's centred-rank shaping the update then follows a uniformly random ranking of the members, which
is what a real search's update is when its fitness carries no information about the directions (the
ranks make the fitness's scale irrelevant, and Adam the gradient estimate's). Such a search takes
about a second, so a few hundred give the null distribution of every reading of an answer:

* ``bench_mujoco.found.slopes`` on the training pairs under the start: g' on ordered pairs (does the
  answer keep optimising them?) and misordered ones, psi' (the SFT term's weight), phi^-1';
* the displacement |theta - theta_0| from the start, and the gradient field's cosine with the start's.

Each ``--answer`` (an objective file found by a real search of the same recipe's space) is read the
same way and placed in the null: its quantile and one-sided p-values ((k + 1) / (n + 1), k the null
searches at or beyond it, either side). A reading whose p-value is large is one that any search
moving this far would have produced, signal or not.

    python benchmarks/null_search.py --recipe recipes/discover/tla_1s_learned_noisy03_cpu.yaml \\
        --answer recipes/discover/found/tla-1s-learned-noisy03-cpu.json --searches 200 --out runs/null/noisy03

Arguments after the options are recipe overrides (``key.sub=value``). ``--out`` writes ``null.json``
(every null answer's readings, each answer's, the p-values, the machine) and ``null.png``
(a histogram per reading, the answers marked).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# (reading, label) in the order printed and plotted
READINGS = (("g_ordered_median", "g' on ordered pairs (median)"),
            ("g_misordered_median", "g' on misordered pairs (median)"),
            ("psi_median", "psi' (median over the log-likelihoods)"),
            ("phi_inv_below_0", "phi^-1' below 0 nats (median)"),
            ("phi_inv_above_0", "phi^-1' above 0 nats (median)"),
            ("displacement", "|theta - theta_0|"),
            ("field_cosine_with_start", "gradient field's cosine with the start's"))


def read_answer(obj, theta, prepared, lengths) -> dict:
    """One answer's readings (``READINGS``) on the training pairs under the start."""
    from bench_mujoco.found import closest, slopes

    s = slopes(obj, prepared.start_logps)
    cos = closest(obj, prepared.start_logps, lengths, {"start": prepared.space.base})["start"]
    return {"g_ordered_median": s["g_ordered"]["median"], "g_misordered_median": s["g_misordered"]["median"],
            "psi_median": s["psi"]["median"], "phi_inv_below_0": s["phi_inv"]["median_below_0"],
            "phi_inv_above_0": s["phi_inv"]["median_above_0"],
            "displacement": float(np.linalg.norm(np.asarray(theta, np.float64) - np.asarray(prepared.space.x0, np.float64))),
            "field_cosine_with_start": cos}


def null_means(space, strategy, generations: int, searches: int, first_seed: int = 10_000):
    """The strategy's mean after ``generations`` of pure-noise fitness, for each of ``searches`` searches
    (seeds ``first_seed + i``: directions and fitness draws both)."""
    from mpo import es

    for i in range(searches):
        rng = np.random.default_rng([first_seed + i, 0x0A11])
        result = es.search(lambda pop, keys, g: rng.standard_normal(pop.shape[0]), space.x0, strategy, generations,
                           seed=first_seed + i, show_progress=False)
        yield result.mean


def place(value, null) -> dict:
    """Where ``value`` sits in the ``null`` sample: quantile, and one-sided p-values for 'as high' and 'as low'."""
    null = np.asarray([x for x in null if x is not None], np.float64)
    if value is None or not null.size:
        return {"quantile": None, "p_high": None, "p_low": None}
    n = null.size
    return {"quantile": float(np.mean(null < value)), "p_high": float((np.sum(null >= value) + 1) / (n + 1)),
            "p_low": float((np.sum(null <= value) + 1) / (n + 1))}


def answer_labels(paths) -> list[tuple[str, str]]:
    """(label, path) per answer: the file's stem, or its run folder's name for a run's objective.json;
    made unique with a count."""
    out, seen = [], {}
    for path in paths:
        p = Path(path)
        label = p.parent.name if p.name == "objective.json" and p.parent.name else p.stem
        seen[label] = seen.get(label, 0) + 1
        out.append((label if seen[label] == 1 else f"{label} ({seen[label]})", path))
    return out


def summary(null_rows: list[dict], answers: dict) -> dict:
    out = {"null": {}, "answers": {}}
    for key, _ in READINGS:
        col = np.asarray([r[key] for r in null_rows if r[key] is not None], np.float64)
        out["null"][key] = {"mean": float(col.mean()), "sd": float(col.std(ddof=1)) if col.size > 1 else None,
                            "p5": float(np.quantile(col, 0.05)), "p95": float(np.quantile(col, 0.95))}
    for name, row in answers.items():
        out["answers"][name] = {key: {"value": row[key], **place(row[key], [r[key] for r in null_rows])}
                                for key, _ in READINGS}
    return out


def table(s: dict, start_row: dict) -> str:
    names = list(s["answers"])
    head = ["reading", "start", "null: mean ± sd (5th-95th)"] + [f"{n}: value (p high / low)" for n in names]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for key, label in READINGS:
        n = s["null"][key]
        cells = [label, f"{start_row[key]:.3g}", f"{n['mean']:.3g} ± {n['sd']:.2g} ({n['p5']:.3g} to {n['p95']:.3g})"]
        for name in names:
            a = s["answers"][name][key]
            cells.append("-" if a["value"] is None else f"{a['value']:.3g} ({a['p_high']:.3f} / {a['p_low']:.3f})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(path, null_rows, answers, start_row, title):
    from mpo.plots import pyplot, save

    plt = pyplot()
    if plt is None:
        return None
    fig, grid = plt.subplots(2, 4, figsize=(13.0, 6.0))
    axes = grid.ravel()
    for ax, (key, label) in zip(axes, READINGS):
        ax.hist([r[key] for r in null_rows if r[key] is not None], bins=30, color="0.7", label="null searches")
        ax.axvline(start_row[key], color="k", ls=":", label="start")
        for i, (name, row) in enumerate(answers.items()):
            if row[key] is not None:
                ax.axvline(row[key], color=f"C{i}", label=name)
        ax.set_title(label, fontsize=8)
    handles, labels = axes[0].get_legend_handles_labels()
    axes[-1].axis("off")  # seven readings, eight panels: the last holds the legend
    axes[-1].legend(handles, labels, fontsize=8, loc="center")
    fig.suptitle(title, fontsize=9)
    return save(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--recipe", required=True, help="the mpo discover recipe whose search is controlled")
    ap.add_argument("--answer", action="append", default=[], help="an objective file found by a search of this recipe's space")
    ap.add_argument("--searches", type=int, default=200, help="null searches (about a second each)")
    ap.add_argument("--out", help="a folder for null.json and null.png")
    args, overrides = ap.parse_known_args(argv)
    if args.searches < 2:
        ap.error(f"--searches: at least 2 null searches (a spread needs two), got {args.searches}")

    from tqdm import tqdm

    from bench_mujoco.discover import load_recipe, prepare
    from bench_mujoco.discover_recipe import resolved
    from bench_mujoco.found import answer_point
    from bench_mujoco.xla_cpu import pin_xla_cpu
    from mpo.errors import MPOError
    from mpo.provenance import git_commit, machine, versions

    pin_xla_cpu()
    try:
        r = resolved(load_recipe(args.recipe, overrides), args.recipe)
        if r.search.space != "learned":
            print(f"{args.recipe}: search.space is {r.search.space!r}; the null control reads learned-space answers",
                  file=sys.stderr)
            return 2
        t0 = time.time()
        p = prepare(r, args.recipe)
        lengths = np.stack([p.data["len_c"], p.data["len_r"]], 1)
        answers = {label: read_answer(*answer_point(a, p.space), p, lengths) for label, a in answer_labels(args.answer)}
    except MPOError as e:
        print(e, file=sys.stderr)
        return 2
    start_row = read_answer(p.space.base, p.space.x0, p, lengths)
    t1 = time.time()
    null_rows = [read_answer(p.space.objective(m), m, p, lengths)
                 for m in tqdm(null_means(p.space, r.strategy, r.generations, args.searches), total=args.searches,
                               unit="search", desc="null searches")]
    s = summary(null_rows, answers)
    result = {"recipe": args.recipe, "overrides": overrides, "space_dim": p.space.dim, "generations": r.generations,
              "strategy": {k: getattr(r.strategy, k) for k in ("name", "population", "sigma", "sigma_decay", "learning_rate", "shaping")},
              "searches": args.searches, "start": start_row, **s, "null_rows": null_rows,
              "seconds": {"prepare_and_read_answers": round(t1 - t0, 1), "null_searches": round(time.time() - t1, 1)},
              "machine": machine(), "versions": versions(), "commit": git_commit()}
    print(table(s, start_row))
    print(json.dumps({k: v for k, v in result.items() if k != "null_rows"}))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "null.json").write_text(json.dumps(result, indent=1) + "\n")
        plot(out / "null.png", null_rows, answers, start_row, f"{r.name}: {args.searches} pure-noise searches")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
