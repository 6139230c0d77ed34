"""Pool finished ``mpo bench`` runs of one recipe at other seeds (a discovery's fresh-seed comparison
run again with ``comparison.seed=K``, say) into one table: each cell's agents from every run together,
mean ± SE over all of them, and, with ``--discovered LABEL``, the discovery's verdict on the pooled cells.

    python benchmarks/bench_pool_seeds.py RUN_SEED1 RUN_SEED3 [--discovered "discovered on noisy-0.3" --setting noisy-0.3]
        [--out pooled.md --plot pooled.png]

The runs must be finished (DONE), share everything but ``seed``, ``name`` and ``output_dir`` (the
same task, datasets, rows, settings, training and evaluation), and have different seeds; otherwise exit 2
naming the run. A cell that diverged in any run is reported as diverged, not pooled from the others.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

APART = ("seed", "name", "output_dir", "description")  # what may differ between the pooled runs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="finished mpo bench run folders")
    ap.add_argument("--discovered", metavar="LABEL", help="a row to judge against the best other row")
    ap.add_argument("--setting", help="the setting --discovered was searched on: its verdict, then the others (default: each setting)")
    ap.add_argument("--out", help="also write the table (markdown) here")
    ap.add_argument("--plot", help="also draw the pooled cells as the bench's bar plot (PNG) here")
    args = ap.parse_args(argv)

    from bench_mujoco.discover import judge, judge_setting
    from bench_mujoco.report import plot, table_markdown
    from mpo.statistics import mean_se

    first, seeds, cells, diverged = None, [], {}, {}
    for run in map(Path, args.runs):
        if not (run / "DONE").is_file():
            ap.exit(2, f"{run}: not a finished mpo bench run (no DONE); run its command to the end\n")
        recipe = yaml.safe_load((run / "resolved_recipe.yaml").read_text())
        same = {k: v for k, v in recipe.items() if k not in APART}
        if first is None:
            first = same
        elif same != first:
            keys = sorted(k for k in set(same) | set(first) if same.get(k) != first.get(k))
            ap.exit(2, f"{run}: its recipe differs from {args.runs[0]}'s in {', '.join(keys)}; only {', '.join(APART)} may\n")
        if recipe["seed"] in seeds:
            ap.exit(2, f"{run}: seed {recipe['seed']} is already pooled\n")
        seeds.append(recipe["seed"])
        results = json.loads((run / "results.json").read_text())
        for c in results["cells"]:
            cells.setdefault((c["objective"], c["setting"]), []).append(c)
        for d in results.get("diverged", []):
            diverged.setdefault((d["objective"], d["setting"]), {**d, "reason": f"seed {recipe['seed']}: {d['reason']}"})
    pooled = []
    for (objective, setting), cs in cells.items():
        if (objective, setting) in diverged or len(cs) != len(seeds):
            continue
        per_agent = [m for c in cs for m in c["per_agent"]]
        mean, se = mean_se(per_agent)
        pooled.append({"objective": objective, "setting": setting, "mean": mean, "se": se,
                       "n_agents": len(per_agent), "episodes": cs[0]["episodes"], "per_agent": per_agent})
    settings = [s["name"] for s in first["settings"]]
    objectives = [o["label"] for o in first["objectives"]]
    text = table_markdown(first["task"], settings, objectives, pooled, {}, first["evaluation"]["episodes"],
                          list(diverged.values()))
    text += f"\nPooled seeds: {', '.join(map(str, seeds))} ({', '.join(args.runs)}).\n"
    if args.discovered:
        results = {"cells": pooled, "diverged": list(diverged.values())}
        if args.setting:  # the setting searched, then the others (``judge``)
            text += "\n" + judge(results, args.setting, args.discovered)["text"] + "\n"
        else:
            readings = [judge_setting(results, s, args.discovered) for s in settings]
            text += "".join("\n" + x["text"] + "\n" for x in readings if x is not None)
    print(text, end="")
    if args.out:
        Path(args.out).write_text(text)
    if args.plot:
        plot(Path(args.plot), first["task"], settings, objectives, pooled, {}, list(diverged.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
