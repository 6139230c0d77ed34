"""Pool several verifiable-instruction bench runs that share their held-out prompts (the same preset at
other training seeds, say) into one IFEval table, through the bench's own ``ifeval_table`` and
``ifeval_markdown``: each accuracy as mean ± SE over every run's seeds, each row's gain over the start
model paired by prompt (each prompt's verdict averaged over the pooled seeds).

    python benchmarks/ifeval_pool_runs.py runs/bench_llm/ifeval_quick_corrected runs/bench_llm/ifeval_quick_corrected_seed1
    python benchmarks/ifeval_pool_runs.py runs/bench_llm/ifeval_quick_corrected_six --against "TA-MPO (2)"

``--against LABEL`` adds every other row's difference from that row, paired by prompt at the training
seeds both have (prompt-level strict, points, mean ± SE over prompts; rows trained at one seed share its
minibatch order): the comparison between two objectives, not each one's against the start model.
``--setting-against NAME`` adds each row's difference between every other setting and that one, the
same way: what a setting (noisy labels, say) costs each objective on the same held-out prompts. One run
is enough for either.

    python benchmarks/ifeval_pool_runs.py runs/bench_llm/ifeval_quick_noisy --setting-against base

``--partial`` also takes runs not finished yet (a grid of hours under way), pooling their finished
cells only, and says so at the top of the table.

    python benchmarks/ifeval_pool_runs.py runs/bench_llm/ifeval_grid --partial --against SFT

Refused (exit 2): a run not finished (without ``--partial``), runs whose held-out prompts, start-model verdicts, rows, settings
or model differ, or two runs that trained a cell with the same seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def paired_against(scored: dict, *, row: str | None = None, setting: str | None = None) -> list[str]:
    """One line per (row, setting) of ``scored`` (-> {training seed: the cell's ifeval.json}): its
    prompt-level strict difference, paired by prompt at the seeds both sides have, from ``row``'s cells
    on the same setting, or (``setting`` given instead) from the same row's cells on ``setting``."""
    from bench_llm.ifeval_run import paired_at_shared_seeds
    from mpo.statistics import mean_se

    if (row is None) == (setting is None):
        raise ValueError("paired_against: give exactly one of row and setting")
    lines = []
    for (label, s), by_seed in scored.items():
        base = (row, s) if row is not None else (label, setting)
        paired = paired_at_shared_seeds(by_seed, scored[base]) if base != (label, s) and base in scored else None
        if paired is not None:
            m, se = mean_se(paired[0])
            name = f"{label} / {s}" if row is not None else f"{label}: {s} against {setting}"
            n = paired[1]
            seeds = "" if n == len(by_seed) == len(scored[base]) else f" ({n} shared seed{'s' * (n > 1)})"
            lines.append(f"- {name}: {m:+.1f} ± {se:.1f}{seeds}")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="ifeval_bench run folders (each with DONE)")
    ap.add_argument("--out", help="also write the table (markdown) here")
    ap.add_argument("--against", metavar="LABEL", help="also each row's paired difference from this row")
    ap.add_argument("--setting-against", metavar="NAME",
                    help="also each row's paired difference between every other setting and this one")
    ap.add_argument("--partial", action="store_true",
                    help="also runs not finished yet: their finished cells only (the table says so)")
    args = ap.parse_args(argv)

    from bench_llm.ifeval_recipe import load_recipe
    from bench_llm.ifeval_run import finished_cell, ifeval_markdown, ifeval_table
    from bench_llm.run import cell_dir
    from mpo.errors import MPOError

    first, first_key, start, held, scored, unfinished = None, None, None, None, {}, []
    for run in map(Path, args.runs):
        if not (run / "DONE").exists():
            if not args.partial:
                ap.exit(2, f"{run}: not a finished ifeval_bench run (no DONE); run its mpo bench-llm command to the "
                           f"end, or pass --partial to pool its finished cells\n")
            if not (run / "reference" / "ifeval.json").exists():
                ap.exit(2, f"{run}: no cell of it has started yet (no reference/ifeval.json)\n")
            unfinished.append(run.name)
        try:
            r = load_recipe(run / "resolved_recipe.yaml")
        except MPOError as e:
            ap.exit(2, f"{run}: {e}\n")
        run_held = json.loads((run / "prompts.json").read_text())
        run_start = json.loads((run / "reference" / "ifeval.json").read_text())
        key = ([o.label for o in r.objectives], [s.name for s in r.settings], r.model)
        if first is None:
            first, first_key, start, held = r, key, run_start, run_held
        elif run_held != held or run_start["prompt_strict"] != start["prompt_strict"]:
            ap.exit(2, f"{run}: its held-out prompts or the start model's verdicts differ from {args.runs[0]}'s\n")
        elif key != first_key:
            ap.exit(2, f"{run}: rows, settings or model differ from {args.runs[0]}'s: {key} against {first_key}\n")
        for row in r.objectives:
            for s in r.settings:
                for k in range(r.seeds):
                    cell = cell_dir(run, row.label, s.name, k) / "ifeval.json"
                    if not cell.exists():  # a diverged cell: the run's own table leaves it out too
                        continue
                    if run.name in unfinished and finished_cell(cell.parent) is None:  # still running
                        continue
                    seed, by_seed = r.seed + k, scored.setdefault((row.label, s.name), {})
                    if seed in by_seed:
                        ap.exit(2, f"{cell}: training seed {seed} of {row.label} / {s.name} is already pooled\n")
                    by_seed[seed] = json.loads(cell.read_text())
    r = dataclasses.replace(first, name="pooled: " + ", ".join(Path(x).name for x in args.runs))
    text = ifeval_markdown(r, ifeval_table(r, start, scored))
    if unfinished:
        cells = sum(len(v) for v in scored.values())
        text = (f"**Partial: {', '.join(unfinished)} not finished; {cells} finished cells pooled, the rest left out.**"
                f"\n\n" + text)
    seeds = "; ".join(f"{label} / {s}: training seeds {sorted(v)}" for (label, s), v in scored.items())
    text += f"\nPooled cells: {seeds}.\n"
    labels = list(dict.fromkeys(label for label, _ in scored))
    if args.against:
        if args.against not in labels:
            ap.exit(2, f"--against {args.against!r}: no such row; the rows are {labels}\n")
        text += f"\nPaired by prompt against {args.against} (prompt strict, points, mean ± SE over prompts):\n\n"
        text += "".join(line + "\n" for line in paired_against(scored, row=args.against))
    if args.setting_against:
        names = [s.name for s in first.settings]
        if args.setting_against not in names:
            ap.exit(2, f"--setting-against {args.setting_against!r}: no such setting; the settings are {names}\n")
        text += (f"\nEach row paired by prompt against its own cells on {args.setting_against} (prompt strict, points, "
                 f"mean ± SE over prompts):\n\n")
        text += "".join(line + "\n" for line in paired_against(scored, setting=args.setting_against))
    print(text, end="")
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
