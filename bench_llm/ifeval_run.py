"""``mpo bench-llm RECIPE`` for ``kind: ifeval_bench``: a real model aligned on verifiable instructions,
the whole chain top to bottom.

    build (cached: prompts, the start model's samples, their checker scores) -> settings' pairs
    -> the start model's greedy outputs on the held-out prompts (the reference) and its accuracies
    -> for each (objective, setting, seed): mpo train -> mpo eval generate -> mpo eval alpaca (ifeval judge)
    -> mpo eval report (win rate against the start model, prompt-level strict accuracy beside it)
       and the IFEval table: the four accuracies of every row, and each row's gain over the start model

Each cell is an ordinary ``mpo train`` run folder with the ``eval/`` folder ``eval.generate`` and
``eval.alpaca`` write, plus ``ifeval.json`` (the four accuracies and every held-out prompt's verdicts).

Run folder (``output_dir``)::

    resolved_recipe.yaml, run.json        the recipe as run; versions, seed, cache folder
    prompts.json                          the held-out prompt records (what the judge checks)
    data/<setting>/train.jsonl            each setting's preference rows (+ data.json: what was dropped)
    data/<setting>/train.ref.jsonl        the same with the start model's reference log-likelihoods, computed
                                          once and shared by the rows that need them (+ reference.json)
    reference/                            the start model's greedy outputs and ifeval.json
    cells/<row>/<setting>/seed-<k>/       one mpo train run folder per cell, with eval/ and ifeval.json
    table.md, table.csv, runs.csv, report.json   mpo eval report over the cells
    ifeval.md, ifeval.json                IFEval's four accuracies per row and setting, gains over the start
    constraints.png                       per constraint type: the share followed (strict), start and rows
    gains.png                             each row's gain over the start model per setting (with the tables)
    timings.json                          wall time of each stage; DONE when everything finished

A killed run resumes where it stopped: finished cells are skipped.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from mpo.plots import save as save_figure
from mpo.provenance import run_info
from mpo.recipe import start_run
from mpo.run_folder import is_done, write_json_atomic
from mpo.statistics import mean_se

from .build import outputs, write_jsonl
from .ifeval_build import build, model_identity, setting_rows
from .ifeval_recipe import IFEvalBenchRecipe, resolved, sft_row
from .run import _quiet_libraries, cell_dir, cell_name, cell_overrides, check_finished_cell, train_cell

log = logging.getLogger("mpo.bench_llm")
ACCURACIES = ("prompt_level_strict", "instruction_level_strict", "prompt_level_loose", "instruction_level_loose")


def run(recipe: IFEvalBenchRecipe, source: str | None = None, workers: int = 1, only: tuple[str, ...] = ()) -> Path:
    """The whole chain (module docstring); ``workers`` > 1 trains and generates that many cells at once,
    each in a process of its own with the CPU's cores shared out (``run_cells``). ``only`` (rows, or
    ``row / setting``): train just those cells now; the run stays unfinished (partial tables, no DONE)
    until a run without it has done the rest."""
    from tqdm.auto import tqdm

    from eval.generate import GenerationSettings
    from eval.report import write_report

    r = resolved(recipe, source)
    wanted = select_cells(r, only, source)
    folder, started = start_run(r, "bench-llm", source, name=r.name)
    if not started:
        return folder.path
    _quiet_libraries()
    timings: dict = {}

    t0 = time.perf_counter()
    built = build(r)
    timings["build"] = time.perf_counter() - t0
    timings["built"] = json.loads((built.folder / "manifest.json").read_text()).get("seconds")
    folder.write_json("run.json", run_info(command="bench-llm", name=r.name, seed=r.seed, status="running",
                                           cache=str(built.folder), model=model_identity(r.model)))
    held = built.prompts["held_out"]
    prompts_file = folder.write_json("prompts.json", held)

    data_paths = {}
    for s in r.settings:
        rows, counts = setting_rows(built, s, r.prompt_seed)
        if len(rows) < 2:
            from mpo.errors import InputError

            raise InputError(f"{source or r.name}: settings.{s.name}: only {len(rows)} preference pairs ({counts}); "
                             f"raise prompts.train or sampling.samples")
        data_paths[s.name] = write_jsonl(folder.path / "data" / s.name / "train.jsonl", rows)
        write_json_atomic(folder.path / "data" / s.name / "data.json", {"setting": s.name, "kind": s.kind,
                                                                        "flip": s.flip, **counts})

    t0 = time.perf_counter()
    shared = share_reference(r, data_paths, folder.path)  # reference log-likelihoods once per pool
    timings["reference_precompute"] = time.perf_counter() - t0

    greedy = GenerationSettings(max_new_tokens=r.evaluation.max_new_tokens, batch_size=r.evaluation.batch_size)
    instructions = [x["prompt"] for x in held]
    t0 = time.perf_counter()
    reference = outputs(Path(r.model), instructions, folder.path / "reference", greedy, "start")
    start = score_outputs(reference, held)
    write_json_atomic(folder.path / "reference" / "ifeval.json", start)
    timings["reference_outputs"] = time.perf_counter() - t0

    cells = grid_cells(r)
    jobs = [(row, s, k, cell_dir(folder.path, row.label, s.name, k), shared.get((row.label, s.name), data_paths[s.name]))
            for row, s, k in cells]
    results: dict[int, tuple] = {}  # cell index -> (seconds per stage, failure or None, ifeval.json), as cells finish
    for i, (row, s, k, cell, data) in enumerate(jobs):  # a resumed run: what earlier runs finished, read once
        t = finished_cell(cell)
        if t is not None:
            check_finished_cell(row, cell, cell_overrides(row, s, k, cell, Path(r.model), data, r.seed))
            results[i] = (t, None, json.loads((cell / "ifeval.json").read_text()))
    todo = [i for i in range(len(jobs)) if wanted[i] and i not in results]
    bar = tqdm(total=len(results) + len(todo), initial=len(results), desc="bench-llm cells", unit="cell",
               dynamic_ncols=True)
    if results and len(results) < len(cells):
        _, _, failed, scored = tally(folder.path, jobs, results)
        write_ifeval_tables(folder, r, start, scored, failed, partial=(len(results), len(cells)))
    for i, t, failure in run_cells(r, jobs, todo, held, greedy, reference, prompts_file, workers):
        cell = jobs[i][3]
        results[i] = (t, failure, None if failure is not None else json.loads((cell / "ifeval.json").read_text()))
        row, s, k = cells[i]
        bar.update(1)
        bar.set_postfix_str(f"{row.label} / {s.name} / seed {k} done")
        if len(results) < len(cells):
            _, _, failed, scored = tally(folder.path, jobs, results)
            write_ifeval_tables(folder, r, start, scored, failed, partial=(len(results), len(cells)))
    bar.close()
    if len(results) < len(cells):  # --only: the cells asked for are done, the others wait for a whole run
        log.info("%s: %d of %d cells done; the rest when the same command runs without --only", folder.path,
                 len(results), len(cells))
        return folder.path
    cell_dirs, per_cell, failed, scored = tally(folder.path, jobs, results)
    timings["workers"] = workers
    timings["cells"] = per_cell
    for stage in ("train", "generate", "judge"):
        timings[f"{stage}_total"] = sum(c.get(stage, 0.0) for c in per_cell)
    if not cell_dirs:
        from mpo.errors import NonFiniteError

        raise NonFiniteError(f"every cell of {folder.path} diverged (first: {failed[0]['reason']})")

    write_report(cell_dirs, folder.path, title=f"Verifiable-instruction bench {r.name}: win rate against the start "
                                               f"model ({r.evaluation.judge} judge) and prompt-level strict accuracy")
    write_ifeval_tables(folder, r, start, scored, failed)
    plot_constraints(folder.path, held, start, scored)
    folder.write_json("timings.json", timings)
    folder.write_json("run.json", run_info(command="bench-llm", name=r.name, seed=r.seed, status="done",
                                           cache=str(built.folder), model=model_identity(r.model), failed_cells=failed,
                                           timings={k: v for k, v in timings.items() if k != "cells"}))
    folder.finish(cells=len(cells))
    return folder.path


def tally(run_dir: Path, jobs: list[tuple], results: dict[int, tuple]) -> tuple[list, list, list, dict]:
    """The finished cells (``results``: index -> (seconds per stage, failure or None, ifeval.json)) in grid
    order, whatever order they finished in: (cell folders, seconds per stage, diverged cells,
    {(row label, setting): {seed index: its ifeval.json}})."""
    cell_dirs, per_cell, failed, scored = [], [], [], {}
    for i in sorted(results):
        (row, s, k, cell, _), (t, failure, doc) = jobs[i], results[i]
        where = str(cell.relative_to(run_dir))
        if failure is not None:  # a diverged run is a result of the bench: recorded, the grid goes on
            failed.append({"cell": where, "objective": row.label, "setting": s.name, "seed": k, **failure})
            continue
        per_cell.append({"cell": where, **t})
        cell_dirs.append(str(cell))
        scored.setdefault((row.label, s.name), {})[k] = doc
    return cell_dirs, per_cell, failed, scored


def select_cells(r: IFEvalBenchRecipe, only: tuple[str, ...], source: str | None = None) -> list[bool]:
    """For each cell of ``grid_cells(r)``: is it one of ``only`` (row labels, or ``row / setting``; every
    cell if ``only`` is empty)? An entry that names no row or cell is refused with the rows named."""
    cells = grid_cells(r)
    if not only:
        return [True] * len(cells)
    names = {row.label for row, _, _ in cells} | {f"{row.label} / {s.name}" for row, s, _ in cells}
    for name in only:
        if name not in names:
            from mpo.errors import ConfigError

            raise ConfigError(f"{source or r.name}: --only {name!r}: no such row or cell; the rows are "
                              f"{[row.label for row in r.objectives]}, a cell is 'row / setting' "
                              f"(settings {[x.name for x in r.settings]})")
    return [row.label in only or f"{row.label} / {s.name}" in only for row, s, _ in cells]


def run_cells(r: IFEvalBenchRecipe, jobs: list[tuple], indices: list[int], held: list[dict], greedy, reference: Path,
              prompts_file: Path, workers: int = 1):
    """Trains the cells ``indices`` of ``jobs`` (none finished: ``run`` reads those back) and yields (cell
    index, seconds per stage, failure or None) as each finishes. One worker: each cell in turn, in this
    process. More: in grid order on a pool of ``workers`` processes (spawned, so nothing of this
    process's torch state is shared), each with ``cores // workers`` torch threads: on 2 cores two
    one-thread cells do 1.26x the work of one two-thread cell (benchmarks/parallel_cells.py), since much
    of a step is not spread over threads. A cell's numbers depend on its thread count (summation
    order), which its ``timing.json`` records."""
    if workers == 1:
        for i in indices:
            yield (i, *run_cell(r, *jobs[i], held, greedy, reference, prompts_file))
        return
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed

    if not indices:
        return
    cores = len(os.sched_getaffinity(0))
    threads = max(1, cores // workers)
    if workers > cores:
        log.warning("--workers %d on %d cores: more cell processes than cores, each slower than it would be alone "
                    "(and each holds its own model in memory)", workers, cores)
    with ProcessPoolExecutor(max_workers=min(workers, len(indices)), mp_context=multiprocessing.get_context("spawn"),
                             initializer=_worker_start, initargs=(threads,)) as pool:
        futures = {pool.submit(run_cell, r, *jobs[i], held, greedy, reference, prompts_file): i for i in indices}
        try:
            for f in as_completed(futures):
                yield (futures[f], *f.result())
        except BaseException:
            for f in futures:  # cells not started yet stay for the next run; those running finish
                f.cancel()
            raise


def _worker_start(threads: int) -> None:
    """A cell worker: its share of the cores, and no progress bars of its own (the parent has the grid's)."""
    import os

    _die_with_parent()
    os.environ["OMP_NUM_THREADS"] = str(threads)
    os.environ["TQDM_DISABLE"] = "1"
    import torch

    torch.set_num_threads(threads)
    _quiet_libraries()


def _die_with_parent() -> None:
    """Linux: this process gets SIGTERM when the grid's process ends, however it ends (a plain ``kill``
    of the parent reaches no worker otherwise, and each would train on with nothing to report to)."""
    import ctypes
    import signal

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: Ctrl-C still reaches the workers (one process group)
        pass


def grid_cells(r: IFEvalBenchRecipe) -> list[tuple]:
    """The (objective, setting, seed) cells in the order they run: seed-major, so that a grid stopped
    part-way (it takes hours on a CPU) has every row and setting at seed 0 before any at seed 1, and the
    partial ifeval.md is a whole one-seed table as early as it can be."""
    return [(row, s, k) for k in range(r.seeds) for row in r.objectives for s in r.settings]


def write_ifeval_tables(folder, r: IFEvalBenchRecipe, start: dict, scored: dict, failed: list[dict],
                        partial: tuple[int, int] | None = None) -> None:
    """``ifeval.json`` and ``ifeval.md`` of the cells scored so far; ``partial`` (cells done, cells in all)
    while the grid goes on, said at the top of both files so that they are not read as the finished table."""
    table = ifeval_table(r, start, scored)
    text = ifeval_markdown(r, table)
    if partial is not None:
        done, total = partial
        short = sorted(f"{label} / {s}" for (label, s), docs in scored.items() if len(docs) < r.seeds)
        table["partial"] = {"cells_done": done, "cells": total, "fewer_seeds": short}
        text = (f"**Partial: {done} of {total} cells done; the run goes on (DONE marks its end).**"
                + (f" {len(short)} of the {len(scored)} rows and settings in it at fewer than {r.seeds} seeds so far "
                   f"(ifeval.json: partial.fewer_seeds)." if short else "") + "\n\n" + text)
    if failed:
        text += "\nDiverged runs (not in the table):\n" + "\n".join(
            f"- {f['objective']}, {f['setting']}, seed {f['seed']}: {f['reason'][:200]} ({f['cell']})" for f in failed) + "\n"
    folder.write_json("ifeval.json", table)
    folder.write_text("ifeval.md", text)
    plot_gains(folder.path, table, partial)


def plot_gains(run_dir: Path, table: dict, partial: tuple[int, int] | None = None) -> Path | None:
    """``gains.png``: each row's gain in prompt-level strict accuracy over the start model per setting,
    with its standard error (paired by prompt) as a bar; cells not run yet are left empty."""
    from mpo.plots import pyplot

    plt = pyplot()
    if plt is None:
        return None
    rows, settings = table["rows"], table["settings"]
    fig, ax = plt.subplots(figsize=(7.5, 0.17 * len(rows) * len(settings) + 1.4))
    h = 0.8 / len(settings)
    for j, setting in enumerate(settings):
        ys, means, ses = [], [], []
        for i, label in enumerate(rows):
            g = table["cells"].get(label, {}).get(setting, {}).get("gain")
            if g is not None:
                ys.append(i + (j - (len(settings) - 1) / 2) * h)
                means.append(g["mean"])
                ses.append(g["se"] or 0.0)
        ax.barh(ys, means, h, xerr=ses, label=setting, capsize=2)
    ax.axvline(0.0, color="0.3", lw=0.8)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels(rows, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("gain over the start model, prompt-level strict accuracy (points), ± SE paired by prompt", fontsize=8)
    start = table["start"]["prompt_level_strict"]["accuracy"]
    ax.set_title(f"{table['model']}: start {start:.1f} on {table['held_out_prompts']} held-out prompts"
                 + (f" (partial: {partial[0]} of {partial[1]} cells)" if partial else ""), fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    return save_figure(fig, Path(run_dir) / "gains.png", dpi=110)


def share_reference(r: IFEvalBenchRecipe, data_paths: dict, run_dir: Path) -> dict:
    """{(row label, setting): data file with the reference log-likelihoods}: computed once per setting's
    pool (``llm.reference``) for the rows whose objective has a reference, and given to each such row
    whose start model, tokenizer and truncation are those it was computed with (``signature``); every
    other row trains on the plain file (and computes its own, as any ``mpo train`` run)."""
    from llm.recipe import load_recipe as load_llm
    from llm.reference import precompute, signature

    rows = []
    for row in r.objectives:
        llm = load_llm(row.recipe, [*row.overrides, f"model.name_or_path={r.model}"])
        if llm.stage_objective(len(llm.stages) - 1).needs_reference:
            rows.append((row, signature(llm)))
    if not rows:
        return {}
    first, sig = rows[0]
    out = {}
    for name, path in data_paths.items():
        ref = path.with_name("train.ref.jsonl")
        info_file = path.with_name("reference.json")
        if not (ref.is_file() and info_file.is_file()):
            info = precompute(first.recipe, [*first.overrides, f"model.name_or_path={r.model}"], path, ref)
            info.update(computed_with=first.label, shared_by=[row.label for row, s in rows if s == sig])
            write_json_atomic(info_file, info)
        out.update({(row.label, name): ref for row, s in rows if s == sig})
    return out


def score_outputs(outputs_file: Path, held: list[dict]) -> dict:
    """IFEval's four accuracies of an outputs file on the held-out prompts, with every prompt's verdicts."""
    from .ifeval_checkers import accuracies, score

    by = {o["instruction"]: o["output"] for o in json.loads(Path(outputs_file).read_text())}
    results = [score(x, by[x["prompt"]]) for x in held]
    return {"accuracies": accuracies(results), "prompt_strict": [all(v["strict"]) for v in results],
            "held_out_pair": [x["held_out_pair"] for x in held], "results": results}


def run_cell(r: IFEvalBenchRecipe, row, setting, k: int, cell: Path, data: Path, held: list[dict], greedy,
             reference: Path, prompts_file: Path) -> tuple[dict, dict | None]:
    """One cell: ``mpo train``, generation, judging and checking; (seconds per stage, failure or None)."""
    from eval.alpaca import judge_outputs

    import torch

    name = cell_name(row, setting, k)
    t0 = time.perf_counter()
    failure = train_cell(row, cell, cell_overrides(row, setting, k, cell, Path(r.model), data, r.seed))
    t = {"train": time.perf_counter() - t0}
    if failure is not None:
        return t, failure
    t0 = time.perf_counter()
    out = outputs(cell, [x["prompt"] for x in held], cell / "eval", greedy, name)
    t["generate"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    judge_outputs(out, reference=str(reference), judge=r.evaluation.judge, name=name,
                  judge_overrides=[f"completions_kwargs.prompts_file={prompts_file}"], length_controlled="off",
                  labels={"objective": row.label, "model": r.model, "dataset": setting.name}, run_dir=str(cell))
    doc = score_outputs(out, held)
    write_json_atomic(cell / "ifeval.json", doc)
    t["judge"] = time.perf_counter() - t0
    t["torch_threads"] = torch.get_num_threads()
    write_json_atomic(cell / "timing.json", t)
    return t, None


def finished_cell(cell: Path) -> dict | None:
    """A finished cell's seconds per stage (its ``timing.json``), or None if it has not finished."""
    timing_file = cell / "timing.json"
    if timing_file.is_file() and is_done(cell) and (cell / "ifeval.json").is_file():
        return json.loads(timing_file.read_text())
    return None


def prompt_verdicts(docs: list[dict]) -> list[float]:
    """Each held-out prompt's prompt-level strict verdict, averaged over the docs (a cell's seeds)."""
    return [sum(float(d["prompt_strict"][i]) for d in docs) / len(docs) for i in range(len(docs[0]["prompt_strict"]))]


def paired_difference(docs: list[dict], baseline: list[dict]) -> list[float]:
    """Per held-out prompt, in points: the docs' verdict minus the baseline's (each averaged over its
    seeds). Its mean ± SE over prompts is a paired comparison: the prompts' difficulty cancels."""
    return [100 * (a - b) for a, b in zip(prompt_verdicts(docs), prompt_verdicts(baseline), strict=True)]


def paired_at_shared_seeds(a: dict, b: dict) -> tuple[list[float], int] | None:
    """``a`` minus ``b`` (each {seed: ifeval.json}) per held-out prompt, at the seeds both have (each
    side's verdicts averaged over them), and how many; None if they share none. Rows trained at the same
    seed share its minibatch order and so part of its effect on the model: pairing them at other seeds
    (a partial grid, a diverged cell) would count that effect as a difference between the objectives."""
    shared = sorted(set(a) & set(b))
    if not shared:
        return None
    return paired_difference([a[k] for k in shared], [b[k] for k in shared]), len(shared)


def ifeval_table(r: IFEvalBenchRecipe, start: dict, scored: dict) -> dict:
    """Per row and setting: each accuracy's mean over seeds (± SE over seeds; with one seed, the SE over
    prompts), the gain in prompt-level strict accuracy over the start model, paired by prompt (each
    prompt's verdict averaged over seeds, minus the start model's; mean ± SE over prompts), and the same
    difference from the SFT row's cell on that setting at the seeds both have (``against_sft``), where the
    grid has one. ``scored``: {(row label, setting): {seed: ifeval.json}}."""
    sft = sft_row(r)
    cells = {}
    for (label, setting), by_seed in scored.items():
        docs = list(by_seed.values())
        cell = {"seeds": len(docs)}
        for acc in ACCURACIES:
            vals = [d["accuracies"][acc]["accuracy"] for d in docs]
            m, se = mean_se(vals)
            cell[acc] = {"mean": m, "se": se if se is not None else docs[0]["accuracies"][acc]["standard_error"],
                         "se_over": "seeds" if se is not None else "prompts"}
        diff = paired_difference(docs, [start])
        m, se = mean_se(diff)
        unseen = [d for d, u in zip(diff, start["held_out_pair"]) if u]
        cell["gain"] = {"mean": m, "se": se, "n": len(diff),
                        "held_out_pairs": mean_se(unseen)[0] if unseen else None, "n_held_out_pairs": len(unseen)}
        paired = (paired_at_shared_seeds(by_seed, scored[(sft, setting)])
                  if sft is not None and label != sft and (sft, setting) in scored else None)
        if paired is not None:
            m, se = mean_se(paired[0])
            cell["against_sft"] = {"mean": m, "se": se, "seeds": paired[1]}
        cells.setdefault(label, {})[setting] = cell
    return {"start": start["accuracies"], "rows": [row.label for row in r.objectives],
            "settings": [s.name for s in r.settings], "cells": cells, "model": r.model, "sft_row": sft,
            "held_out_prompts": len(start["prompt_strict"])}


def _pm(m, se) -> str:
    return f"{m:.1f}" if se is None else f"{m:.1f} ± {se:.1f}"


def ifeval_markdown(r: IFEvalBenchRecipe, t: dict) -> str:
    head = ["objective"] + [f"{s}: {a}" for s in t["settings"] for a in ("prompt strict", "gain", "inst strict",
                                                                           "prompt loose", "inst loose")]
    lines = [f"# {r.name}: IFEval accuracies (%) on {t['held_out_prompts']} held-out prompts, {r.model}", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    st = t["start"]
    lines.append("| *start model* | " + " | ".join(
        f"{_pm(st['prompt_level_strict']['accuracy'], st['prompt_level_strict']['standard_error'])} | - | "
        f"{st['instruction_level_strict']['accuracy']:.1f} | {st['prompt_level_loose']['accuracy']:.1f} | "
        f"{st['instruction_level_loose']['accuracy']:.1f}" for _ in t["settings"]) + " |")
    for label in t["rows"]:
        parts = []
        for s in t["settings"]:
            c = t["cells"].get(label, {}).get(s)
            if c is None:
                parts.append("- | - | - | - | -")
                continue
            g = c["gain"]
            parts.append(f"{_pm(c['prompt_level_strict']['mean'], c['prompt_level_strict']['se'])} | "
                         f"{g['mean']:+.1f} ± {g['se'] or 0:.1f} | {c['instruction_level_strict']['mean']:.1f} | "
                         f"{c['prompt_level_loose']['mean']:.1f} | {c['instruction_level_loose']['mean']:.1f}")
        lines.append(f"| {label} | " + " | ".join(parts) + " |")
    lines += ["", "Prompt strict: prompt-level strict accuracy, mean over seeds ± SE over seeds (one seed: over "
                  "prompts). Gain: its difference from the start model, paired by prompt (each prompt's verdict "
                  "averaged over seeds), mean ± SE over prompts. Inst: instruction level; loose: lm-eval's loose "
                  "rules. Checkers: lm-eval's IFEval instructions."]
    if len(t["settings"]) > 1:  # the wide table's gains alone, one column a setting
        lines += ["", "Gain over the start model (prompt strict, points, paired by prompt; seeds in brackets):", "",
                  "| objective | " + " | ".join(t["settings"]) + " |", "|" + " --- |" * (len(t["settings"]) + 1)]
        for label in t["rows"]:
            cells = [t["cells"].get(label, {}).get(x) for x in t["settings"]]
            lines.append(f"| {label} | " + " | ".join(
                "-" if c is None else f"{c['gain']['mean']:+.1f} ± {c['gain']['se'] or 0:.1f} ({c['seeds']})"
                for c in cells) + " |")
    sft = t.get("sft_row")
    if sft is not None and any("against_sft" in c for row in t["cells"].values() for c in row.values()):
        lines += ["", f"Against {sft} on the chosen answers: each row's prompt strict minus {sft}'s on the same setting "
                      f"(points, paired by prompt at the seeds both have, each side's verdicts averaged over them; "
                      f"how many in brackets):", "",
                  "| objective | " + " | ".join(t["settings"]) + " |", "|" + " --- |" * (len(t["settings"]) + 1)]
        for label in t["rows"]:
            if label == sft:
                continue
            cells = [t["cells"].get(label, {}).get(x) for x in t["settings"]]
            lines.append(f"| {label} | " + " | ".join(
                "-" if c is None or "against_sft" not in c else
                f"{c['against_sft']['mean']:+.1f} ± {c['against_sft']['se'] or 0:.1f} ({c['against_sft']['seeds']})"
                for c in cells) + " |")
    return "\n".join(lines) + "\n"


def row_colours(plt, n: int) -> list:
    """n distinct colours, none grey (the start model's): tab10 repeats after 10 rows and has a grey,
    so a larger grid takes tab20's dark hues first, then its light ones."""
    if n <= 9:
        return [plt.get_cmap("tab10")(i) for i in (0, 1, 2, 3, 4, 5, 6, 8, 9)[:n]]
    order = [0, 2, 4, 6, 8, 10, 12, 16, 18, 1, 3, 5, 7, 9, 11, 13, 17, 19]  # 14 and 15 are grey
    return [plt.get_cmap("tab20")(order[i % len(order)]) for i in range(n)]


def plot_constraints(run_dir: Path, held: list[dict], start: dict, scored: dict) -> Path | None:
    """Per constraint type (rows of the figure), the share of held-out instructions followed (strict) by
    the start model and by each row, one panel per setting (each row's seeds pooled)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None

    def shares(docs) -> dict:
        c: dict = {}
        for d in docs:
            for x, r in zip(held, d["results"]):
                for i, ok in zip(x["instruction_id_list"], r["strict"]):
                    c.setdefault(i, [0, 0])
                    c[i][0] += ok
                    c[i][1] += 1
        return {k: a / b for k, (a, b) in c.items()}

    base = shares([start])
    types = sorted(base, key=lambda k: (base[k], k))
    settings = list(dict.fromkeys(s for _, s in scored))  # the recipe's order, as the tables have it
    labels = list(dict.fromkeys(label for label, _ in scored))
    colour = dict(zip(labels, row_colours(plt, len(labels))))  # by label: a row missing a setting shifts none
    fig, axes = plt.subplots(1, len(settings), figsize=(4.5 * len(settings) + 2.5, 0.28 * len(types) + 1.5),
                             squeeze=False, sharey=True)
    h = 0.8 / (len(labels) + 1)
    for ax, setting in zip(axes[0], settings):
        series = [("start model", base)] + [(lab, shares(scored[(lab, setting)].values())) for lab in labels
                                            if (lab, setting) in scored]
        for j, (lab, sh) in enumerate(series):
            ys = [i + (j - len(series) / 2) * h for i in range(len(types))]
            ax.barh(ys, [100 * sh.get(t, 0.0) for t in types], h, label=lab, color="0.6" if j == 0 else colour[lab])
        ax.set_title(setting, fontsize=9)
        ax.set_xlabel("followed (strict), % of held-out instructions", fontsize=8)
        ax.set_xlim(0, 100)
    axes[0][0].set_yticks(range(len(types)))
    axes[0][0].set_yticklabels([t.split(":")[1] for t in types], fontsize=7)
    axes[0][-1].legend(fontsize=7, loc="lower right")
    return save_figure(fig, Path(run_dir) / "constraints.png", dpi=110)
