"""``mpo bench-llm RECIPE``: the LLM bench's whole chain, readable top to bottom.

    build (cached)  -> settings' data -> held-out instructions -> start and good generator judged
    -> for each (objective, setting, seed): mpo train -> mpo eval generate -> mpo eval alpaca
    -> mpo eval report (Table 2's layout, true reward beside the win rate) and a plot

Each cell is an ordinary ``mpo train`` run folder (its recipe, run.json, metrics, adapter) with an
``eval/`` folder written by ``eval.generate`` and ``eval.alpaca``, exactly what the commands of the
same names write: rerun or inspect any cell with them. The reference outputs every win rate is
measured against are the start model's (greedy), so 50% is "no better than where training began".

Run folder (``output_dir``)::

    resolved_recipe.yaml, run.json        the recipe as run; versions, seed, cache folder
    data/<setting>/train.jsonl            the preference rows of each setting (+ data.json: counts)
    instructions.json                     the held-out evaluation instructions
    reference/                            start model's outputs (the reference), judged against itself
    good_generator/                       the good generator's outputs, judged against the reference
    cells/<row>/<setting>/seed-<k>/       one mpo train run folder per cell, with eval/
    table.md, table.csv, runs.csv, report.json   mpo eval report over the cells
    true_reward.png                       true reward per row and setting (mean ± SE over seeds)
    timings.json                          wall time of each stage; DONE when everything finished

A killed run resumes where it stopped: finished cells are skipped (``mpo train`` returns at once for a
finished run folder, generation and judging reuse their outputs and annotation cache).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from mpo.plots import save as save_figure
from mpo.provenance import run_info
from mpo.recipe import label_folder, start_run
from mpo.run_folder import is_done, write_json_atomic

from .build import build, distinct_instructions, outputs, setting_rows, write_jsonl
from .recipe import LLMBenchRecipe, judge_overrides, load_recipe, resolved


__all__ = ["run", "load_recipe"]


def _slug(label: str) -> str:
    """A row's cell folder (validated by ``bench_llm.recipe``: a letter or digit, no two rows alike)."""
    return label_folder(label).lower()


def cell_dir(run: Path, label: str, setting: str, k: int) -> Path:
    """Where a bench run keeps the cell of one row, setting and seed index: cells/<row>/<setting>/seed-<k>."""
    return Path(run) / "cells" / _slug(label) / setting / f"seed-{k}"


def _quiet_libraries() -> None:
    import datasets
    import transformers

    datasets.disable_progress_bars()
    transformers.logging.set_verbosity_error()


def generate(model_or_run: Path, instructions: list[str], out: Path, r: LLMBenchRecipe, name: str) -> Path:
    """Greedy outputs for the held-out instructions (``build.outputs``)."""
    from eval.generate import GenerationSettings

    settings = GenerationSettings(max_new_tokens=r.evaluation.max_new_tokens, batch_size=r.evaluation.batch_size)
    return outputs(model_or_run, instructions, out, settings, name)


def judge(outputs: Path, reference: Path, r: LLMBenchRecipe, labels: dict, run_dir: Path | None, name: str) -> dict:
    """``mpo eval alpaca`` with the task's judge, its bias and temperature those of the recipe."""
    from eval.alpaca import judge_outputs

    return judge_outputs(outputs, reference=str(reference), judge=r.evaluation.judge, name=name,
                         judge_overrides=judge_overrides(r),
                         length_controlled="off", labels=labels, run_dir=str(run_dir) if run_dir else None)


def run(recipe: LLMBenchRecipe, source: str | None = None) -> Path:
    from tqdm.auto import tqdm

    from eval.report import write_report

    r = resolved(recipe, source)
    folder, started = start_run(r, "bench-llm", source, name=r.name)
    if not started:
        return folder.path
    _quiet_libraries()
    timings: dict = {}

    t0 = time.perf_counter()
    built = build(r)
    timings["build"] = time.perf_counter() - t0  # ~0 when cached; what building took is timings["built"]
    timings["built"] = json.loads((built.folder / "manifest.json").read_text()).get("seconds")
    folder.write_json("run.json", run_info(command="bench-llm", name=r.name, seed=r.seed, status="running",
                                           cache=str(built.folder)))

    data_paths = {}
    for s in r.settings:
        rows, info = setting_rows(built, s, r.data_seed)
        data_paths[s.name] = write_jsonl(folder.path / "data" / s.name / "train.jsonl", rows)
        write_json_atomic(folder.path / "data" / s.name / "data.json", {"setting": s.name, "kind": s.kind,
                                                                        "flip": s.flip, **info})
    held_out = distinct_instructions(r.evaluation.instructions, r.data_seed + 30, tuple(r.task.kinds),
                                     frozenset(built.prompts), "evaluation.instructions")
    folder.write_json("instructions.json", {"instructions": held_out})

    t0 = time.perf_counter()
    reference = generate(built.start_model, held_out, folder.path / "reference", r, "start")
    good = generate(built.good_model, held_out, folder.path / "good_generator", r, "good-generator")
    ceiling = judge(good, reference, r, {"objective": "good generator", "model": "bench-llm", "dataset": "-"}, None,
                    "good-generator")
    timings["reference_outputs"] = time.perf_counter() - t0

    cells = [(row, s, k) for row in r.objectives for s in r.settings for k in range(r.seeds)]
    cell_dirs, per_cell, failed = [], [], []
    bar = tqdm(cells, desc="bench-llm cells", unit="cell", dynamic_ncols=True)
    for row, s, k in bar:
        bar.set_postfix_str(f"{row.label} / {s.name} / seed {k}")
        cell = cell_dir(folder.path, row.label, s.name, k)
        t, failure = run_cell(r, row, s, k, cell, built.start_model, data_paths[s.name], held_out, reference)
        if failure is not None:  # a diverged run is a result of the bench: recorded, the grid goes on
            failed.append({"cell": str(cell.relative_to(folder.path)), "objective": row.label, "setting": s.name,
                           "seed": k, **failure})
            continue
        per_cell.append({"cell": str(cell.relative_to(folder.path)), **t})
        cell_dirs.append(str(cell))
    bar.close()
    timings["cells"] = per_cell
    for stage in ("train", "generate", "judge"):
        timings[f"{stage}_total"] = sum(c.get(stage, 0.0) for c in per_cell)
    if not cell_dirs:
        from mpo.errors import NonFiniteError

        raise NonFiniteError(f"every cell of {folder.path} diverged (first: {failed[0]['reason']})")

    report = write_report(cell_dirs, folder.path, title=f"LLM bench {r.name}: win rate against the start model "
                                                        f"({r.evaluation.judge} judge) and true reward")
    agreement = ranking_agreement(report["table"])
    text = report["markdown"] + (
        f"\nFor scale: the start model (the bad generator, the reference) has true reward "
        f"{ceiling['reference_true_reward']['mean']:.3f}; the good generator wins {ceiling['win_rate']:.1f}% against it "
        f"with true reward {ceiling['true_reward']['mean']:.3f}.\n")
    text += "\nDoes the judged win rate rank the rows as the true reward does? Kendall's tau over the rows of each " \
            "column: " + ", ".join(f"{k} " + (f"{v['tau']:.2f}" if v["tau"] is not None else "undefined (ties)")
                                   for k, v in agreement.items()) + ".\n"
    if failed:
        text += "\nDiverged runs (not in the table):\n" + "\n".join(
            f"- {f['objective']}, {f['setting']}, seed {f['seed']}: {f['reason'][:200]} ({f['cell']})" for f in failed) + "\n"
    folder.write_text("table.md", text)
    folder.write_json("agreement.json", agreement)
    plot_true_reward(report["table"], folder.path / "true_reward.png", ceiling["true_reward"]["mean"])
    folder.write_json("timings.json", timings)
    folder.write_json("run.json", run_info(command="bench-llm", name=r.name, seed=r.seed, status="done",
                                           cache=str(built.folder), failed_cells=failed,
                                           timings={k: v for k, v in timings.items() if k != "cells"}))
    folder.finish(cells=len(cells))
    return folder.path


def ranking_agreement(table: dict) -> dict:
    """Per column (setting): Kendall's tau between the rows' mean win rates and mean true rewards."""
    from scipy.stats import kendalltau

    out = {}
    for j, (_, setting) in enumerate(table["columns"]):
        cells = [line[j] for line in table["cells"] if line[j] is not None and line[j]["true_reward"] is not None]
        if len(cells) < 2:
            continue
        wr = [c["win_rate"] for c in cells]
        tau, p = kendalltau(wr, [c["true_reward"] for c in cells])
        finite = math.isfinite(tau)  # undefined when one of the two is the same in every row
        out[setting] = {"tau": float(tau) if finite else None, "p_value": float(p) if finite else None,
                        "rows": len(cells)}
    return out


def run_cell(r: LLMBenchRecipe, row, setting, k: int, cell: Path, start_model: Path, data: Path,
             held_out: list[str], reference: Path) -> tuple[dict, dict | None]:
    """One cell: ``mpo train``, then generation and judging; (seconds per stage, failure or None). The
    seconds are those of the run that did the work (``timing.json``), also when a rerun finds it done."""
    timing_file = cell / "timing.json"
    overrides = cell_overrides(row, setting, k, cell, start_model, data, r.seed)
    if timing_file.is_file() and is_done(cell):
        check_finished_cell(row, cell, overrides)
        return json.loads(timing_file.read_text()), None
    name = cell_name(row, setting, k)
    t0 = time.perf_counter()
    failure = train_cell(row, cell, overrides)
    t = {"train": time.perf_counter() - t0}
    if failure is not None:
        return t, failure
    t0 = time.perf_counter()
    outputs = generate(cell, held_out, cell / "eval", r, name)
    t["generate"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    judge(outputs, reference, r, {"objective": row.label, "model": "bench-llm", "dataset": setting.name}, cell, name)
    t["judge"] = time.perf_counter() - t0
    write_json_atomic(timing_file, t)
    return t, None


def cell_name(row, setting, k: int) -> str:
    """A cell's run name: its row, setting and seed index."""
    return f"{_slug(row.label)}-{setting.name}-seed-{k}"


def cell_overrides(row, setting, k: int, cell: Path, start_model: Path, data: Path, seed: int) -> list[str]:
    """What ``mpo train`` of one cell puts on its row's recipe: the start model, the setting's data, the
    cell's folder, its run name and its seed (the grid's seed plus the cell's seed index)."""
    return [*row.overrides, f"model.name_or_path={start_model}", f"data.train.0.name={data}", f"output_dir={cell}",
            f"name={cell_name(row, setting, k)}", f"seed={seed + k}"]


def check_finished_cell(row, cell: Path, overrides: list[str]) -> None:
    """A finished cell was trained from its row's recipe as that recipe reads now; else refused, naming the
    cell, the recipe file and the keys that differ (a grid resumed after a recipe file changed, a shared
    ``_base.yaml`` say, would otherwise mix cells of two recipes in one table)."""
    from llm.recipe import load_recipe, resolved
    from mpo.errors import ConfigError
    from mpo.recipe import dump_yaml
    from mpo.run_folder import check_same_recipe

    try:
        check_same_recipe(cell, dump_yaml(resolved(load_recipe(row.recipe, overrides), str(row.recipe))))
    except ConfigError as e:
        raise ConfigError(f"{e}. The row {row.label!r} ({row.recipe}) has changed since this cell finished: run the "
                          f"grid into another folder (name=...), or restore the recipe") from None


def train_cell(row, cell: Path, overrides: list[str]) -> dict | None:
    """``mpo train`` of one cell (``cell_overrides`` on its row's recipe); None when it finished, else where
    and why it stopped on a non-finite value (the cell's FAILED marker; a rerun of the grid reads it
    instead of training again)."""
    from llm.runner import train
    from mpo.errors import NonFiniteError
    from mpo.run_folder import read_failed

    if read_failed(cell) is None:
        try:
            train(row.recipe, overrides, show_progress=False)
            return None
        except NonFiniteError:
            pass
    doc = read_failed(cell) or {}
    return {"reason": doc.get("reason", ""), "stage": doc.get("stage"), "step": doc.get("step")}


def plot_true_reward(table: dict, path: Path, ceiling: float | None = None) -> Path | None:
    """Bars: the true reward of each row in each setting, mean ± SE over seeds, with the start model's
    and (``ceiling``) the good generator's as lines."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    rows, cols = table["rows"], table["columns"]
    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(rows) * len(cols) / 2), 3.6))
    width = 0.8 / max(len(cols), 1)
    for j, col in enumerate(cols):
        xs, ys, es = [], [], []
        for i, (row, line) in enumerate(zip(rows, table["cells"])):
            c = line[j]
            if c is None or c.get("true_reward") is None:
                continue
            xs.append(i + (j - (len(cols) - 1) / 2) * width)
            ys.append(c["true_reward"])
            es.append(c.get("true_reward_se") or 0.0)
        ax.bar(xs, ys, width, yerr=es, capsize=2, label=col[1])
    ref = table.get("reference_true_reward")
    if ref is not None:
        ax.axhline(ref, color="k", lw=1, ls="--", label="start model")
    if ceiling is not None:
        ax.axhline(ceiling, color="k", lw=1, ls=":", label="good generator")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels(rows, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("true reward (correctness)")
    ax.legend(fontsize=8, ncol=len(cols) + 2, loc="lower left")
    return save_figure(fig, path, dpi=120)
