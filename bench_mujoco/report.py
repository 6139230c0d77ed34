"""The bench's results as Table 1 of the thesis lays them out, and as a plot.

Rows are objectives, columns are dataset settings; each cell is the mean over agents of each agent's
mean return, plus or minus the standard error over agents. The best mean of each column is bold, and
so is any other whose interval (mean +- SE) overlaps the best one's (the thesis underlines "the highest,
or two highest if their confidence interval overlaps"). The two dataset agents follow as reference rows
(mean +- SE over episodes).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from mpo.run_folder import write_text_atomic

AGENT_NAMES = {"tla": {"good": "target agent", "bad": "original agent"},
               "hopper": {"good": "expert agent", "bad": "bad agent"}}


def _fmt(mean, se) -> str:
    return f"{mean:.0f} ± {se:.0f}" if se is not None else f"{mean:.0f}"


def best_marks(cells: dict, settings: list, objectives: list) -> set:
    """(objective, setting) pairs to mark: the best mean, and any whose interval overlaps it."""
    marks = set()
    for s in settings:
        col = [(o, cells[(o, s)]) for o in objectives if (o, s) in cells]
        if not col:
            continue
        top_o, top = max(col, key=lambda x: x[1]["mean"])
        lo = top["mean"] - (top["se"] or 0.0)
        for o, c in col:
            if o == top_o or c["mean"] + (c["se"] or 0.0) >= lo:
                marks.add((o, s))
    return marks


def table_markdown(task: str, settings: list, objectives: list, results: list, agents: dict,
                   episodes: int, diverged: list = ()) -> str:
    cells = {(c["objective"], c["setting"]): c for c in results}
    failed = {(d["objective"], d["setting"]) for d in diverged}
    marks = best_marks(cells, settings, objectives)
    n_agents = {c["n_agents"] for c in results}
    lines = [f"| objective | {' | '.join(settings)} |", "| --- |" + " --- |" * len(settings)]
    for o in objectives:
        row = []
        for s in settings:
            c = cells.get((o, s))
            if c is None:
                row.append("diverged" if (o, s) in failed else "")
                continue
            text = _fmt(c["mean"], c["se"])
            row.append(f"**{text}**" if (o, s) in marks else text)
        lines.append(f"| {o} | {' | '.join(row)} |")
    names = AGENT_NAMES.get(task, {"good": "good agent", "bad": "bad agent"})
    for key in ("good", "bad"):
        if key in agents:
            a = agents[key]
            lines.append(f"| *{names[key]} ({key}, dataset)* | " + " | ".join([f"*{_fmt(a['mean'], a['se'])}*"] * len(settings)) + " |")
    note = (f"\nReturn on `{task}`: mean ± standard error over {'/'.join(map(str, sorted(n_agents)))} agents of each "
            f"agent's mean over {episodes} episodes (the dataset agents: over episodes). Bold: the best of each "
            f"column and any whose interval overlaps it.\n")
    if diverged:  # a result of the objective, as in bench_llm's tables
        note += "\nDiverged cells (not in the table):\n" + "".join(
            f"- {d['objective']}, {d['setting']}: {d['reason'][:300]} ({d['cell']})\n" for d in diverged)
    return "\n".join(lines) + "\n" + note


def table_csv(results: list) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["setting", "objective", "mean", "se", "n_agents", "episodes"])
    for c in results:
        w.writerow([c["setting"], c["objective"], f"{c['mean']:.3f}", "" if c["se"] is None else f"{c['se']:.3f}",
                    c["n_agents"], c["episodes"]])
    return buf.getvalue()


def per_agent_csv(results: list) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["setting", "objective", "agent", "mean_return", "episodes"])
    for c in results:
        for a, m in enumerate(c["per_agent"]):
            w.writerow([c["setting"], c["objective"], a, f"{m:.3f}", c["episodes"]])
    return buf.getvalue()


def plot(path: Path, task: str, settings: list, objectives: list, results: list, agents: dict,
         diverged: list = ()) -> Path | None:
    """Grouped bars (objectives within each setting) with standard errors; the agents as lines; a
    diverged cell written where its bar would be."""
    import numpy as np

    from mpo.plots import pyplot, save

    plt = pyplot()
    if plt is None:
        return None

    cells = {(c["objective"], c["setting"]): c for c in results}
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 + 0.35 * len(objectives) * len(settings)) + 2.2, 4.2))
    width = 0.8 / max(1, len(objectives))
    x = np.arange(len(settings))
    cmap = plt.get_cmap("tab20" if len(objectives) > 10 else "tab10")
    bars = []
    for j, o in enumerate(objectives):
        means = [cells[(o, s)]["mean"] if (o, s) in cells else np.nan for s in settings]
        ses = [(cells[(o, s)]["se"] or 0.0) if (o, s) in cells else 0.0 for s in settings]
        xs = x - 0.4 + width * (j + 0.5)
        ax.bar(xs, means, width, yerr=ses, capsize=2, label=o, color=cmap(j))
        bars += [(bx, m) for bx, m in zip(xs, means) if np.isfinite(m)]
        for bx, s in zip(xs, settings):
            if any((d["objective"], d["setting"]) == (o, s) for d in diverged):
                ax.text(bx, 0.0, " diverged", rotation=90, ha="center", va="bottom", fontsize=6, color=cmap(j))
    names = AGENT_NAMES.get(task, {"good": "good agent", "bad": "bad agent"})
    for key, style in (("good", "--"), ("bad", ":")):
        if key in agents:
            ax.axhline(agents[key]["mean"], color="k", ls=style, lw=1, label=f"{names[key]} ({agents[key]['mean']:.0f})")
    tops = [agents[k]["mean"] for k in ("good", "bad") if k in agents]
    ref = tops or ([float(np.median([m for _, m in bars]))] if bars else [])
    if ref:
        # a diverging row (LPO at thousands below zero) would flatten every other bar: cut the axis at
        # twice the agents' gap (or the median bar's size) below the lower agent (the median bar), and
        # write the cut bars' means at the cut
        floor = min(0.0, min(ref) - 2 * max(max(ref) - min(ref), abs(max(ref)), 1.0))
        cut = [(bx, m) for bx, m in bars if m < floor]
        lo, hi = ax.get_ylim()
        lo = floor if cut else lo
        ax.set_ylim(lo, max(hi, max(ref) + 0.06 * (max(ref) - lo)))  # room above the agents' lines
        for bx, m in cut:
            ax.text(bx, floor, f" {m:.0f} (cut)", rotation=90, ha="center", va="bottom", fontsize=6)
    ax.set_xticks(x, settings)
    ax.set_ylabel(f"return on {task}")
    ax.set_title(f"{task}: offline preference optimisation, mean ± SE over agents")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)  # outside: bars stay visible
    return save(fig, path)


def write_report(run_dir, r, results: list, agents: dict, diverged: list = ()) -> None:
    run_dir = Path(run_dir)
    settings = [s.name for s in r.settings]
    objectives = [o.label for o in r.objectives]
    md = table_markdown(r.task, settings, objectives, results, agents, r.evaluation.episodes, diverged)
    write_text_atomic(run_dir / "table.md", f"# {r.name}: {r.description or r.task}\n\n{md}")
    write_text_atomic(run_dir / "table.csv", table_csv(results))
    write_text_atomic(run_dir / "results.csv", per_agent_csv(results))
    plot(run_dir / "plot.png", r.task, settings, objectives, results, agents, diverged)
