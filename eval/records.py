"""Instruction sets and outputs on disk, in AlpacaEval's format, and the check that two sets match.

AlpacaEval's format is a JSON list of records ``{"instruction", "output", "generator", "dataset"}``.
We read that, JSON Lines, CSV and Parquet (a column ``instruction``, optional ``output``, ``generator``,
``dataset``) and, for instruction sets only, a JSON list of strings. Only plain data formats are read
(never pickles).

``check_same_instructions`` is the guard AlpacaEval does not have: ``alpaca_eval.evaluate`` joins model
and reference outputs on ``instruction`` with an inner join and only warns when rows fall out, which
silently shrinks the denominator of the win rate. Here a mismatch is an error that names the
instructions missing on either side.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Iterable, Sequence

from mpo.errors import FileFormatError, InputError
from mpo.inputs import existing_file, read_text
from mpo.run_folder import json_safe, write_text_atomic

log = logging.getLogger("eval.records")

FORMATS = (".json", ".jsonl", ".csv", ".parquet")


# -- small file helpers ------------------------------------------------------------------------------


def sha256_file(path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def write_records_json(path, records: Sequence[dict]) -> Path:
    """AlpacaEval's format: an indented JSON list of records, written atomically."""
    return write_text_atomic(path, json.dumps(json_safe(list(records)), indent=2, ensure_ascii=False) + "\n")


# -- reading -------------------------------------------------------------------------------------------


def _read_rows(path: Path) -> list:
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise FileFormatError(f"{path}: unsupported file type {suffix!r}; use one of {', '.join(FORMATS)}")
    if suffix == ".parquet":
        existing_file(path, "input file")
    else:
        text = read_text(path, "input file")  # a folder, a missing file or another encoding: refused, named
    try:
        if suffix == ".json":
            data = json.loads(text)
            if isinstance(data, dict):
                # {"instructions": [...]} or {"data": [...]} wrappers are common; accept one list value
                lists = [v for v in data.values() if isinstance(v, list)]
                if len(lists) != 1:
                    raise FileFormatError(f"{path}: expected a JSON list of records (AlpacaEval's format), "
                                          f"got an object with keys {sorted(data)[:8]}")
                data = lists[0]
            if not isinstance(data, list):
                raise FileFormatError(f"{path}: expected a JSON list of records, got {type(data).__name__}")
            return data
        if suffix == ".jsonl":
            rows = []
            for i, line in enumerate(text.splitlines(), 1):
                if line.strip():
                    try:
                        rows.append(json.loads(line))
                    except json.JSONDecodeError as e:
                        raise FileFormatError(f"{path}: line {i} is not valid JSON: {e}") from None
            return rows
        import io

        import pandas as pd

        try:
            df = pd.read_csv(io.StringIO(text), keep_default_na=False) if suffix == ".csv" else pd.read_parquet(path)
        except (ValueError, OSError) as e:  # pandas' ParserError is a ValueError; pyarrow's errors too
            raise FileFormatError(f"{path}: not a readable {suffix[1:]} file: {str(e).splitlines()[0][:200]}") from None
        return df.to_dict(orient="records")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except json.JSONDecodeError as e:
        raise FileFormatError(f"{path}: not valid JSON: {e}") from None


def _norm_row(row, path: Path, i: int, need_output: bool) -> dict:
    if isinstance(row, str) and not need_output:
        row = {"instruction": row}
    if not isinstance(row, dict):
        raise FileFormatError(f"{path}: row {i} is a {type(row).__name__}, expected a record with 'instruction'")
    if "instruction" not in row:
        raise FileFormatError(f"{path}: row {i} has no 'instruction' (keys: {sorted(row)[:8]}); each record "
                              f"needs 'instruction'{' and output' if need_output else ''}")
    if not isinstance(row["instruction"], str) or not row["instruction"].strip():
        raise FileFormatError(f"{path}: row {i}: 'instruction' must be a non-empty string, got {row['instruction']!r:.60}")
    if row.get("input"):
        raise FileFormatError(f"{path}: row {i} has a non-empty 'input'; AlpacaEval 2 instructions carry no separate "
                              f"input: merge it into 'instruction'")
    if need_output:
        if "output" not in row:
            raise FileFormatError(f"{path}: row {i} has no 'output'; model and reference files need "
                                  f"'instruction' and 'output' per record")
        if row["output"] is None:
            row = {**row, "output": ""}
        if not isinstance(row["output"], str):
            raise FileFormatError(f"{path}: row {i}: 'output' must be a string, got {type(row['output']).__name__}")
    return row


def load_instructions(path) -> list[dict]:
    """Records with at least ``instruction`` (and ``dataset`` when the file has it)."""
    path = Path(path)
    rows = [_norm_row(r, path, i, need_output=False) for i, r in enumerate(_read_rows(path))]
    if not rows:
        raise FileFormatError(f"{path}: no instructions in the file")
    check_unique(rows, path)
    return [{"instruction": r["instruction"], **({"dataset": str(r["dataset"])} if r.get("dataset") else {})}
            for r in rows]


def load_outputs(path, default_generator: str | None = None) -> list[dict]:
    """Records with ``instruction``, ``output``, ``generator`` (filled from ``default_generator`` if absent)."""
    path = Path(path)
    rows = [_norm_row(r, path, i, need_output=True) for i, r in enumerate(_read_rows(path))]
    if not rows:
        raise FileFormatError(f"{path}: no outputs in the file")
    check_unique(rows, path)
    out = []
    missing_gen = 0
    for r in rows:
        gen = r.get("generator")
        if not gen:
            missing_gen += 1
            gen = default_generator or path.stem
        rec = {"instruction": r["instruction"], "output": r["output"], "generator": str(gen)}
        if r.get("dataset"):
            rec["dataset"] = str(r["dataset"])
        out.append(rec)
    if missing_gen:
        log.warning("%s: %d rows have no 'generator'; named %r", path, missing_gen, out[0]["generator"])
    gens = sorted({r["generator"] for r in out})
    if len(gens) > 1:
        raise FileFormatError(f"{path}: rows name {len(gens)} generators ({', '.join(gens[:5])}); one file holds "
                              f"the outputs of one model")
    return out


# -- checks --------------------------------------------------------------------------------------------


def _short(s: str, n: int = 70) -> str:
    s = " ".join(s.split())
    return repr(s if len(s) <= n else s[: n - 3] + "...")


def check_unique(rows: Sequence[dict], source) -> None:
    seen: dict[str, int] = {}
    dups = []
    for i, r in enumerate(rows):
        j = seen.setdefault(r["instruction"], i)
        if j != i:
            dups.append((j, i, r["instruction"]))
    if dups:
        listed = "; ".join(f"rows {a} and {b}: {_short(s)}" for a, b, s in dups[:5])
        raise FileFormatError(f"{source}: {len(dups)} duplicated instruction(s) ({listed}"
                              f"{'; ...' if len(dups) > 5 else ''}); AlpacaEval joins model and reference on the "
                              f"instruction text, so each instruction must appear once")


def check_same_instructions(model: Sequence[dict], reference: Sequence[dict], model_source, reference_source) -> None:
    """Raise ``InputError`` naming the instructions that one side has and the other lacks."""
    m = {r["instruction"] for r in model}
    ref = {r["instruction"] for r in reference}
    if m == ref:
        return
    missing = [r["instruction"] for r in reference if r["instruction"] not in m]   # in reference order
    extra = [r["instruction"] for r in model if r["instruction"] not in ref]
    parts = []
    if missing:
        parts.append(f"{len(missing)} reference instruction(s) have no model output: "
                     + "; ".join(_short(s) for s in missing[:5]) + ("; ..." if len(missing) > 5 else ""))
    if extra:
        parts.append(f"{len(extra)} model instruction(s) are not in the reference: "
                     + "; ".join(_short(s) for s in extra[:5]) + ("; ..." if len(extra) > 5 else ""))
    stripped = {" ".join(s.split()) for s in extra}
    n_ws = sum(" ".join(s.split()) in stripped for s in missing)
    hint = (f" {n_ws} of the missing ones differ only in whitespace: keep instruction strings byte-for-byte."
            if n_ws else "")
    raise InputError(
        f"model outputs {model_source} ({len(m)} instructions) and reference outputs {reference_source} "
        f"({len(ref)}) do not cover the same instructions: " + ". ".join(parts) + "." + hint +
        " Generate outputs for the reference's instruction set (mpo eval generate --instructions ...) or pass the "
        "reference outputs that belong to this set; the win rate is not computed on a partial join.")


def order_like(rows: Sequence[dict], order: Iterable[str]) -> list[dict]:
    """``rows`` re-ordered to follow the instruction order ``order`` (same set, checked before)."""
    by = {r["instruction"]: r for r in rows}
    return [by[s] for s in order]
