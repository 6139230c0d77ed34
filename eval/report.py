"""Several judged runs in the layout of the thesis's Table 2, as Markdown and CSV.

Rows are objectives, columns (base model, dataset) pairs; a cell is ``WR±SE (LC±SE)``; the best win
rate and, separately, the best length-controlled win rate of each column are in bold (Markdown) or
starred (CSV). A missing length-controlled value shows as ``n/a`` with the reason in a note. When the
judge computes a true reward (``fn_true_reward``, e.g. the LLM bench's ``synthetic_task``), each column
gets a true-reward column beside it. Several runs of one cell that differ in their training seed
(run.json) are averaged, with standard errors over seeds (``aggregate``).

A run's labels come, first to last, from ``--label RUN:key=value`` (key: objective, model, dataset),
from the labels stored by ``mpo eval alpaca --label``, and from the training run's ``run.json`` (what
``mpo train`` recorded: its ``labels``, else the last preference stage's objective, the model and the
training datasets), or ``generation.json`` beside the outputs for the model. Models
and datasets show by their last path component (``google/gemma-7b`` -> ``gemma-7b``).
"""

from __future__ import annotations

import csv
import io
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from mpo.errors import ConfigError, FileFormatError, InputError, nearest
from mpo.provenance import run_info
from mpo.run_folder import write_json_atomic, write_text_atomic


log = logging.getLogger("eval.report")

LABEL_KEYS = ("objective", "model", "dataset")



@dataclass
class Entry:
    arg: str                       # what the user passed
    summary_path: Path
    summary: dict
    labels: dict = field(default_factory=dict)
    label_sources: dict = field(default_factory=dict)
    seed: int | None = None        # the training run's seed (run.json), None when unknown


# -- finding summaries ---------------------------------------------------------------------------------


def _summaries_under(folder: Path) -> list[Path]:
    return sorted(folder.glob("*/summary.json"))


def find_summary(arg: str, judge: str | None = None) -> Path:
    p = Path(arg)
    if p.is_file():
        if p.name != "summary.json":
            raise InputError(f"{arg}: expected a run folder, an eval folder or a summary.json written by mpo eval alpaca")
        return p
    if not p.is_dir():
        raise InputError(f"{arg}: no such run folder or file")
    if (p / "summary.json").is_file():
        return p / "summary.json"
    candidates = []
    for base in (p / "eval" / "alpaca_eval", p / "alpaca_eval"):
        candidates += _summaries_under(base)
    if not candidates:
        raise InputError(f"{arg}: no judged results found (looked for {p}/eval/alpaca_eval/*/summary.json and "
                         f"{p}/alpaca_eval/*/summary.json); run `mpo eval alpaca {arg}` first")
    if judge is not None:
        chosen = [c for c in candidates if c.parent.name == judge]
        if not chosen:
            raise InputError(f"{arg}: not judged by {judge!r} (judges found: "
                             f"{', '.join(c.parent.name for c in candidates)}).{nearest(judge, [c.parent.name for c in candidates])}")
        return chosen[0]
    if len(candidates) > 1:
        raise InputError(f"{arg}: judged by several judges ({', '.join(c.parent.name for c in candidates)}); pass "
                         f"--judge NAME to choose one")
    return candidates[0]


# -- labels --------------------------------------------------------------------------------------------


def short(name: str) -> str:
    name = str(name).rstrip("/")
    return name.rsplit("/", 1)[-1] if name else name


def _read_json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise FileFormatError(f"{path}: not valid JSON: {e}") from None
    return doc if isinstance(doc, dict) else {}


def run_labels(info: dict) -> dict:
    """Labels of a training run from its ``run.json`` (what ``mpo train`` records): ``labels`` if present,
    else the objective of its last preference stage (its name and schedule), the model's name and the
    training datasets' names."""
    out = {k: v for k, v in (info.get("labels") or {}).items() if isinstance(v, str) and v}
    objectives = info.get("objectives") or {}
    stages = [s for s in info.get("stages") or [] if isinstance(s, dict)]
    po = [s["name"] for s in stages if s.get("kind") == "po" and s.get("name") in objectives]
    last = objectives.get(po[-1]) if po else (list(objectives.values())[-1] if objectives else None)
    if "objective" not in out and isinstance(last, dict) and isinstance(last.get("name"), str):
        out["objective"] = last["name"]
        sched = (last.get("params") or {}).get("schedule")
        if isinstance(sched, dict):
            sched = sched.get("name")
        if isinstance(sched, str) and last["name"] == "ta_mpo":
            out["objective_schedule"] = sched
    model = info.get("model")
    if "model" not in out and isinstance(model, dict) and isinstance(model.get("name_or_path"), str):
        out["model"] = model["name_or_path"]
    names = info.get("datasets")
    if "dataset" not in out and isinstance(names, list) and names and all(isinstance(n, str) for n in names):
        out["dataset"] = "+".join(short(n) for n in names)
    return out


def run_folder_labels(run_dir: Path) -> tuple[dict, dict]:
    rj = run_dir / "run.json"
    if not rj.is_file():
        return {}, {}
    labels = run_labels(_read_json(rj))
    return labels, {k: str(rj) for k in labels}


TA_MPO_NUMBER = {"linear": 1, "quadratic": 2, "sigmoid": 3}   # the thesis's (1), (2), (3)


def display_objective(name: str, schedule: str | None = None) -> str:
    from mpo.objectives import SPECS

    spec = SPECS.get(str(name).lower())
    base = spec.display if spec is not None else str(name)
    if Path(str(name)).suffix == ".json":
        base = Path(str(name)).stem
    if schedule and str(name).lower() == "ta_mpo" and schedule in TA_MPO_NUMBER:
        return f"{base} ({TA_MPO_NUMBER[schedule]})"
    return f"{base} ({schedule})" if schedule else base


def parse_label_args(items: Sequence[str]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for item in items:
        run, sep, kv = item.rpartition(":")
        key, eq, value = kv.partition("=")
        if not sep or not eq or not run:
            raise ConfigError(f"--label {item!r}: expected RUN:key=value (key one of {', '.join(LABEL_KEYS)})")
        key = key.strip()
        if key not in LABEL_KEYS:
            raise ConfigError(f"--label {item!r}: unknown key {key!r}; one of {', '.join(LABEL_KEYS)}."
                              f"{nearest(key, LABEL_KEYS)}")
        out.setdefault(run, {})[key] = value.strip()
    return out


def resolve_labels(arg: str, summary_path: Path, summary: dict, explicit: dict) -> tuple[dict, dict]:
    labels, sources = {}, {}
    runs = [Path(arg)] if (Path(arg) / "run.json").is_file() else []
    if summary.get("run_dir"):
        runs.append(Path(summary["run_dir"]))
    for run in runs:
        lab, src = run_folder_labels(run)
        for k, v in lab.items():
            labels.setdefault(k, v)
            sources.setdefault(k, src[k])
    if "model" not in labels:
        gen = Path(summary.get("model_outputs", {}).get("path", "")).parent / "generation.json"
        if gen.is_file():
            try:
                name = json.loads(gen.read_text()).get("model", {}).get("name_or_path")
            except json.JSONDecodeError:
                name = None
            if name:
                labels["model"], sources["model"] = name, str(gen)
    verbatim = set()
    for k, v in (summary.get("labels") or {}).items():
        if k in LABEL_KEYS and v:
            labels[k], sources[k] = v, f"{summary_path} (mpo eval alpaca --label)"
            verbatim.add(k)
    for k, v in explicit.items():
        labels[k], sources[k] = v, "--label"
        verbatim.add(k)
    missing = [k for k in LABEL_KEYS if not labels.get(k)]
    if missing:
        raise InputError(f"{arg}: no {', '.join(missing)} label found (looked in --label, {summary_path}'s labels, "
                         f"the run folder's run.json); pass "
                         + " ".join(f"--label {arg}:{k}=..." for k in missing))
    # labels given by the user are shown as given; derived ones by display name / last path component
    out = {"objective": labels["objective"] if "objective" in verbatim else
           display_objective(labels["objective"], labels.get("objective_schedule")),
           "model": labels["model"] if "model" in verbatim else short(labels["model"]),
           "dataset": labels["dataset"] if "dataset" in verbatim else short(labels["dataset"])}
    return out, {k: sources[k] for k in LABEL_KEYS}


def collect(args: Sequence[str], judge: str | None = None, label_args: Sequence[str] = ()) -> list[Entry]:
    explicit = parse_label_args(label_args)
    unknown = [r for r in explicit if r not in args]
    if unknown:
        raise ConfigError(f"--label names {unknown[0]!r}, which is not one of the runs given ({', '.join(args)})")
    entries = []
    for arg in args:
        path = find_summary(arg, judge)
        try:
            summary = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise FileFormatError(f"{path}: not valid JSON: {e}") from None
        for k in ("win_rate", "standard_error", "judge"):
            if k not in summary:
                raise FileFormatError(f"{path}: missing {k!r}; not a summary written by mpo eval alpaca")
        if not summary.get("complete", True):
            raise InputError(f"{path}: the judging is incomplete ({summary.get('n_failed')} failed judgements); "
                             f"rerun mpo eval alpaca for it first")
        labels, sources = resolve_labels(arg, path, summary, explicit.get(arg, {}))
        entries.append(Entry(arg, path, summary, labels, sources, run_seed(summary)))
    return entries


# -- the table -----------------------------------------------------------------------------------------


def _fmt(v, e, digits):
    if v is None:
        return None
    return f"{v:.{digits}f}±{e:.{digits}f}" if e is not None else f"{v:.{digits}f}"


def run_seed(summary: dict) -> int | None:
    """The training seed of a judged run (its run.json), None when unknown."""
    run = summary.get("run_dir")
    if not run or not (Path(run) / "run.json").is_file():
        return None
    seed = _read_json(Path(run) / "run.json").get("seed")
    return seed if isinstance(seed, int) else None


def aggregate(entries: Sequence[Entry]) -> dict:
    """One cell's figures. One run: its win rate with AlpacaEval's standard error (over instructions).
    Several runs of one cell (different training seeds): the mean over seeds with the standard error
    over seeds (``mpo.run_folder.mean_se``), for the win rate, the length-controlled win rate (when every
    run has one) and the true reward (when the judge computes one)."""
    from mpo.statistics import mean_se

    ss = [e.summary for e in entries]
    truth = [(s.get("true_reward") or {}).get("mean") for s in ss]
    if len(ss) == 1:
        s = ss[0]
        t = s.get("true_reward") or {}
        return {"win_rate": s["win_rate"], "standard_error": s.get("standard_error"),
                "lc": s.get("length_controlled_winrate"), "lc_se": s.get("lc_standard_error"),
                "lc_reason": s.get("length_controlled_reason"), "true_reward": t.get("mean"),
                "true_reward_se": t.get("standard_error"), "n_seeds": 1}
    wr, wr_se = mean_se([s["win_rate"] for s in ss])
    lcs = [s.get("length_controlled_winrate") for s in ss]
    lc, lc_se = mean_se(lcs) if all(v is not None for v in lcs) else (None, None)
    tr, tr_se = mean_se(truth) if all(v is not None for v in truth) else (None, None)
    reason = next((s.get("length_controlled_reason") for s in ss if s.get("length_controlled_reason")), None)
    return {"win_rate": wr, "standard_error": wr_se, "lc": lc, "lc_se": lc_se,
            "lc_reason": None if lc is not None else (reason or "not every seed has one"),
            "true_reward": tr, "true_reward_se": tr_se, "n_seeds": len(ss)}


def build_table(entries: Sequence[Entry], digits: int = 1, allow_mixed: bool = False) -> dict:
    if not entries:
        raise InputError("no runs given")
    judges = {(e.summary["judge"].get("name"), e.summary["judge"].get("model")) for e in entries}
    refs = {(e.summary.get("reference") or {}).get("sha256") for e in entries}
    if not allow_mixed and len(judges) > 1:
        raise InputError("the runs were judged by different judges (" + "; ".join(
            f"{e.arg}: {e.summary['judge'].get('name')} / {e.summary['judge'].get('model')}" for e in entries) +
            "); judge them all with the same one (and pass --judge NAME), or --allow-mixed to tabulate anyway")
    if not allow_mixed and len(refs) > 1:
        raise InputError("the runs were compared with different reference outputs (" + "; ".join(
            f"{e.arg}: {(e.summary.get('reference') or {}).get('path')}" for e in entries) + "); use one reference, "
            "or --allow-mixed to tabulate anyway")
    columns, rows, groups = [], [], {}
    for e in entries:
        col = (e.labels["model"], e.labels["dataset"])
        if col not in columns:
            columns.append(col)
        if e.labels["objective"] not in rows:
            rows.append(e.labels["objective"])
        groups.setdefault((e.labels["objective"], col), []).append(e)
    for key, group in groups.items():  # several runs of a cell are seeds of it, or a labelling mistake
        seeds = [e.seed for e in group]
        if len(group) > 1 and (None in seeds or len(set(seeds)) < len(seeds)):
            raise InputError(f"{group[0].arg} and {group[1].arg} both are {key[0]} on {key[1][0]}, {key[1][1]} and "
                             f"are not runs with different training seeds; give one of them another label "
                             f"(--label RUN:objective=...)")
    figures = {key: aggregate(group) for key, group in groups.items()}
    best_wr, best_lc = {}, {}
    for col in columns:
        fs = [figures[(r, col)] for r in rows if (r, col) in figures]
        best_wr[col] = max(f["win_rate"] for f in fs)
        lcs = [f["lc"] for f in fs if f["lc"] is not None]
        best_lc[col] = max(lcs) if lcs else None
    notes, note_of = [], {}
    table = []
    for r in rows:
        line = []
        for col in columns:
            f = figures.get((r, col))
            if f is None:
                line.append(None)
                continue
            lc_text = _fmt(f["lc"], f["lc_se"], digits)
            mark = None
            if lc_text is None:
                reason = f["lc_reason"] or "not computed"
                if reason not in note_of:
                    notes.append(reason)
                    note_of[reason] = len(notes)
                mark = note_of[reason]
            line.append({"wr": _fmt(f["win_rate"], f["standard_error"], digits), "win_rate": f["win_rate"],
                         "lc": lc_text, "note": mark,
                         "best_wr": f["win_rate"] == best_wr[col],
                         "best_lc": lc_text is not None and f["lc"] == best_lc[col],
                         "true_reward": f["true_reward"], "true_reward_se": f["true_reward_se"],
                         "n_seeds": f["n_seeds"], "entries": groups[(r, col)]})
        table.append(line)
    refs_truth = {(e.summary.get("reference_true_reward") or {}).get("mean") for e in entries}
    return {"rows": rows, "columns": columns, "cells": table, "notes": notes, "entries": list(entries),
            "judges": sorted(judges, key=str), "digits": digits,
            "has_true_reward": any(c is not None and c["true_reward"] is not None for line in table for c in line),
            "reference_true_reward": refs_truth.pop() if len(refs_truth) == 1 else None,
            "seeds": sorted({c["n_seeds"] for line in table for c in line if c is not None})}


def _heads(t: dict) -> list[str]:
    """The header row: objective, then per column its win rate and, when there is one, its true reward."""
    head = ["objective"]
    for m, d in t["columns"]:
        head += [f"{m}, {d}"] + ([f"{d}: true reward"] if t.get("has_true_reward") else [])
    return head


def _truth_text(c, digits: int) -> str:
    if c is None or c["true_reward"] is None:
        return "-"
    return _fmt(c["true_reward"], c["true_reward_se"], digits + 2)


def to_markdown(t: dict, title: str | None = None) -> str:
    truth = t.get("has_true_reward")
    head = _heads(t)
    lines = []
    if title:
        lines += [f"**{title}**", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" + "---:|" * (len(head) - 1)]
    for r, line in zip(t["rows"], t["cells"]):
        out = [r]
        for c in line:
            if c is None:
                out += ["-"] + (["-"] if truth else [])
                continue
            wr = f"**{c['wr']}**" if c["best_wr"] else c["wr"]
            lc = (f"**{c['lc']}**" if c["best_lc"] else c["lc"]) if c["lc"] is not None else f"n/a[^{c['note']}]"
            out.append(f"{wr} ({lc})")
            if truth:
                out.append(_truth_text(c, t["digits"]))
        lines.append("| " + " | ".join(out) + " |")
    seeds = t.get("seeds") or [1]
    over = ("standard error over instructions (AlpacaEval's)" if seeds == [1] else
            f"mean over {', '.join(map(str, seeds))} training seeds ± standard error over seeds")
    lines += ["", f"Win rate against the reference outputs, {over} (length-controlled win rate in parentheses); "
                  "best of each column in bold."]
    if truth:
        ref = t.get("reference_true_reward")
        lines.append("True reward: the judge's own unbiased score of each model's outputs (mean ± standard error"
                     + (" over seeds" if seeds != [1] else " over instructions") + ")"
                     + (f"; the reference outputs score {ref:.{t['digits'] + 2}f}." if ref is not None else "."))
    jn = "; ".join(f"{n}" + (f" ({m})" if m else "") for n, m in t["judges"])
    ns = sorted({e.summary.get("n_total") for e in t["entries"]}, key=str)
    lines.append(f"Judge: {jn}. Comparisons per run: {', '.join(str(n) for n in ns)}.")
    for i, n in enumerate(t["notes"], 1):
        lines.append(f"[^{i}]: length-controlled win rate not reported: {n}")
    return "\n".join(lines) + "\n"


def to_csv_wide(t: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    truth = t.get("has_true_reward")
    w.writerow(_heads(t))
    for r, line in zip(t["rows"], t["cells"]):
        out = [r]
        for c in line:
            if c is None:
                out += [""] + ([""] if truth else [])
                continue
            wr = c["wr"] + ("*" if c["best_wr"] else "")
            lc = (c["lc"] + ("*" if c["best_lc"] else "")) if c["lc"] is not None else "n/a"
            out.append(f"{wr} ({lc})")
            if truth:
                out.append(_truth_text(c, t["digits"]))
        w.writerow(out)
    return buf.getvalue()


def to_csv_long(t: dict) -> str:
    """One line per run (every seed of a cell), with the cell's best marks."""
    buf = io.StringIO()
    cols = ["objective", "model", "dataset", "seed", "win_rate", "standard_error", "length_controlled_winrate",
            "lc_standard_error", "length_controlled_reason", "true_reward", "true_reward_se", "n_total", "n_draws",
            "best_win_rate", "best_lc", "judge", "judge_model", "generator", "summary"]
    w = csv.DictWriter(buf, fieldnames=cols)
    w.writeheader()
    for line in t["cells"]:
        for c in line:
            if c is None:
                continue
            for e in c["entries"]:
                s = e.summary
                truth = s.get("true_reward") or {}
                w.writerow({"objective": e.labels["objective"], "model": e.labels["model"],
                            "dataset": e.labels["dataset"], "seed": e.seed, "win_rate": s["win_rate"],
                            "standard_error": s.get("standard_error"),
                            "length_controlled_winrate": s.get("length_controlled_winrate"),
                            "lc_standard_error": s.get("lc_standard_error"),
                            "length_controlled_reason": s.get("length_controlled_reason") or "",
                            "true_reward": truth.get("mean"), "true_reward_se": truth.get("standard_error"),
                            "n_total": s.get("n_total"), "n_draws": s.get("n_draws"), "best_win_rate": c["best_wr"],
                            "best_lc": c["best_lc"], "judge": s["judge"].get("name"),
                            "judge_model": s["judge"].get("model"), "generator": s.get("generator"),
                            "summary": str(e.summary_path)})
    return buf.getvalue()


def write_report(args: Sequence[str], out_dir, judge: str | None = None, label_args: Sequence[str] = (),
                 digits: int = 1, title: str | None = None, allow_mixed: bool = False) -> dict:
    entries = collect(args, judge, label_args)
    t = build_table(entries, digits, allow_mixed)
    out = Path(out_dir)
    md = to_markdown(t, title)
    files = {"markdown": write_text_atomic(out / "table.md", md),
             "csv": write_text_atomic(out / "table.csv", to_csv_wide(t)),
             "runs_csv": write_text_atomic(out / "runs.csv", to_csv_long(t))}
    write_json_atomic(out / "report.json", run_info(
        command="eval report", runs=[{"arg": e.arg, "summary": str(e.summary_path), "labels": e.labels,
                                      "label_sources": e.label_sources} for e in entries],
        files={k: str(v) for k, v in files.items()}))
    return {"markdown": md, "files": files, "table": t}
