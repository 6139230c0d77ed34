"""Preference data for a recipe: load each dataset (Hub or local), select and rename its columns,
take its fraction, mix, shuffle.

Every dataset becomes the three columns TRL's preference trainers read, ``prompt``, ``chosen``,
``rejected``, in one of TRL's two formats:

* plain text: three strings;
* conversational (the format of argilla/dpo-mix-7k): lists of ``{"role", "content"}`` messages,
  rendered with the tokenizer's chat template.

A dataset whose prompt sits inside its chosen and rejected conversations (dpo-mix-7k, capybara) has
no prompt column: set ``columns.prompt: null`` (or leave the default ``prompt`` when there is no such
column) and the shared leading turns become the prompt (TRL's ``extract_prompt``).

Local data: a ``.json``/``.jsonl``/``.parquet``/``.csv``/``.arrow`` file, a folder written by
``Dataset.save_to_disk``, or a folder of such files. Anything else is a Hub dataset id.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from mpo.errors import ConfigError, FileFormatError, InputError, MPOError

from mpo.inputs import check_utf8, read_text

from .checks import looks_like_path

from .recipe import DatasetSpec, DataSpec

log = logging.getLogger("llm")

_BUILDERS = {".json": "json", ".jsonl": "json", ".parquet": "parquet", ".csv": "csv", ".arrow": "arrow"}


ROLES = ("system", "user", "assistant", "tool")


def _where(spec: DatasetSpec) -> str:
    return f"dataset {spec.name} ({spec.split})"


def _read_json_rows(path: Path, what: str) -> tuple[list, list[int]]:
    """The rows of a .json/.jsonl file and the line of each (checked: UTF-8, valid JSON, objects)."""
    text = read_text(path, what)
    lines: list[int] = []
    if path.suffix == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError:
            doc = None  # JSON Lines in a .json file (datasets reads those too)
        if isinstance(doc, list):
            rows = doc
            lines = [0] * len(rows)
        elif isinstance(doc, dict):
            raise FileFormatError(f"{what}: {path}: expected a JSON list of rows ({{prompt, chosen, rejected}} "
                                  f"objects) or JSON Lines, got an object with keys {sorted(doc)[:6]}")
        elif doc is not None:
            raise FileFormatError(f"{what}: {path}: expected a JSON list of rows or JSON Lines")
        else:
            rows = None
    else:
        rows = None
    if rows is None:
        rows = []
        for n, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise FileFormatError(f"{what}: {path}: line {n} is not valid JSON ({e.msg}, column {e.colno}); fix "
                                      f"or delete that line (one JSON object per line)") from None
            lines.append(n)
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise FileFormatError(f"{what}: {path}: row {i}{f' (line {lines[i]})' if lines[i] else ''} is a "
                                  f"{type(row).__name__}, expected an object with the prompt/chosen/rejected columns")
    return rows, lines


def _load_one(spec: DatasetSpec):
    """(dataset, line numbers of its rows or None): a local file or folder, else a Hub dataset."""
    import datasets

    what = _where(spec)
    path = Path(spec.name).expanduser()
    lines = None
    try:
        if path.is_file():
            builder = _BUILDERS.get(path.suffix)
            if builder is None:
                raise ConfigError(f"{spec.name}: unsupported data file type (use {', '.join(_BUILDERS)})")
            if builder == "json":
                rows, lines = _read_json_rows(path, what)  # syntax, encoding and row values first, by line
                _check_raw_rows(rows, lines, spec, what)
            elif builder == "csv":
                check_utf8(path, what)
            return datasets.load_dataset(builder, data_files={spec.split: str(path)}, split=spec.split), lines
        if path.is_dir():
            if (path / "dataset_info.json").exists() or (path / "state.json").exists() or (path / "dataset_dict.json").exists():
                ds = datasets.load_from_disk(str(path))
                if isinstance(ds, datasets.DatasetDict):
                    if spec.split not in ds:
                        raise ConfigError(f"{spec.name}: no split {spec.split!r}; it has {', '.join(ds)}")
                    ds = ds[spec.split]
                return ds, None
            files = [p for p in path.rglob("*") if p.is_file() and p.suffix in _BUILDERS]
            if not files:
                raise InputError(f"{what}: {path} is a folder without data files (no "
                                 f"{'/'.join(_BUILDERS)} files, not a save_to_disk folder); name a data file")
            for f in files:
                if f.suffix in (".json", ".jsonl"):
                    rows, lines_f = _read_json_rows(f, what)
                    _check_raw_rows(rows, lines_f, spec, f"{what}, {f.name}")
                elif f.suffix == ".csv":
                    check_utf8(f, what)
            return datasets.load_dataset(str(path), spec.config, split=spec.split), None
        if looks_like_path(spec.name):
            raise InputError(f"{what}: {spec.name}: no such data file or folder; fix data.*.name (a local "
                             f"{'/'.join(_BUILDERS)} file or folder, or a Hub dataset id)")
        return datasets.load_dataset(spec.name, spec.config, split=spec.split, revision=spec.revision), None
    except MPOError:
        raise
    except (OSError, ValueError, datasets.exceptions.DatasetsError) as e:
        cause = e.__cause__ or e
        raise InputError(f"{what}: could not be loaded: {type(cause).__name__}: {str(cause).splitlines()[0][:300] if str(cause) else ''} "
                         f"(a Hub dataset needs the network or the HF cache; a local file must be "
                         f"{'/'.join(_BUILDERS)} with one row per record)") from None


_MISSING = object()


def _bad_value(x, role: str) -> str | None:
    """Why ``x`` cannot be a prompt/chosen/rejected value (None when it can)."""
    if x is _MISSING or x is None:
        return "is missing (null)"
    if isinstance(x, str):
        return "is an empty string" if role != "prompt" and not x.strip() else None
    if isinstance(x, list):
        if not x and role != "prompt":
            return "is an empty list of messages"
        for k, m in enumerate(x):
            if not isinstance(m, dict) or "role" not in m or "content" not in m:
                return f"message {k} is not a {{role, content}} object"
            if m["role"] not in ROLES:
                return f"message {k} has role {m['role']!r}; roles are {', '.join(ROLES)}"
            if not isinstance(m["content"], str):
                return f"message {k} has content of type {type(m['content']).__name__}, expected a string"
        if role != "prompt" and x and not x[-1]["content"].strip():
            return "ends with an empty message"
        return None
    return f"is of type {type(x).__name__} ({x!r:.40}), expected a string or a list of {{role, content}} messages"


def check_rows(chosen, rejected, prompt, what: str, lines=None) -> list[int]:
    """Check every row's values; returns the rows whose chosen and rejected are identical.

    ``chosen``, ``rejected`` (and ``prompt`` or None) are the columns; ``lines`` the file line of each row."""
    identical = []
    kind = None

    def at(i):
        return f"{what}: row {i}" + (f" (line {lines[i]})" if lines and lines[i] else "")

    for i, (c, r) in enumerate(zip(chosen, rejected)):
        for role, x in (("chosen", c), ("rejected", r)) + ((("prompt", prompt[i]),) if prompt is not None else ()):
            why = _bad_value(x, role)
            if why:
                raise InputError(f"{at(i)}: {role} {why}; fix or remove that row")
        k = (isinstance(c, list), isinstance(r, list)) + ((isinstance(prompt[i], list),) if prompt is not None else ())
        if len(set(k)) > 1 or (kind is not None and k != kind):
            raise InputError(f"{at(i)}: mixes plain strings and message lists (chosen, rejected and prompt must all "
                             f"be strings, or all be lists of {{role, content}} messages, in every row); fix or remove that row")
        kind = k
        if c == r:
            identical.append(i)
    return identical


def _check_raw_rows(rows: list, lines: list, spec: DatasetSpec, what: str) -> None:
    cols = spec.columns
    if not rows:
        return
    has_prompt = cols.prompt is not None and any(cols.prompt in r for r in rows)
    for role in ("chosen", "rejected"):
        name = getattr(cols, role)
        if not any(name in r for r in rows):
            return  # reported with the columns the dataset has (prepare_dataset)
    check_rows([r.get(cols.chosen, _MISSING) for r in rows], [r.get(cols.rejected, _MISSING) for r in rows],
               [r.get(cols.prompt, _MISSING) for r in rows] if has_prompt else None, what, lines)


def _is_messages(x) -> bool:
    return isinstance(x, list) and all(isinstance(m, dict) and "role" in m and "content" in m for m in x)


def prepare_dataset(spec: DatasetSpec, seed: int, shuffle: bool = True, stats: dict | None = None):
    """One dataset as prompt/chosen/rejected, its fraction taken (shuffled with ``seed`` first).

    Every row is checked first (``check_rows``): a missing, empty or wrongly typed value, an unknown
    role or a malformed line is an ``InputError`` naming the row. Rows whose chosen and rejected are
    identical carry no preference: they are dropped and counted (``stats[name]["identical_dropped"]``)."""
    from trl.data_utils import extract_prompt

    ds, lines = _load_one(spec)
    what = _where(spec)
    cols = spec.columns
    for role in ("chosen", "rejected"):
        if getattr(cols, role) not in ds.column_names:
            raise InputError(f"{what}: no column {getattr(cols, role)!r} for the {role} "
                             f"completions; it has {', '.join(ds.column_names)} (set columns.{role})")
    use_prompt = cols.prompt is not None and cols.prompt in ds.column_names
    keep = {cols.chosen: "chosen", cols.rejected: "rejected"}
    if use_prompt:
        keep[cols.prompt] = "prompt"
    keep.update({c: c for c in _reference_columns(ds, what)})
    ds = ds.select_columns(list(keep))
    renames = {k: v for k, v in keep.items() if k != v}
    if renames:
        ds = ds.rename_columns(renames)
    if len(ds) == 0:
        raise InputError(f"{what} is empty")
    identical = check_rows(ds["chosen"], ds["rejected"], ds["prompt"] if use_prompt else None, what, lines)
    if identical:
        log.warning("%s: dropped %d of %d rows whose chosen and rejected are identical (first: row %d)", what,
                    len(identical), len(ds), identical[0])
        drop = set(identical)
        ds = ds.select([i for i in range(len(ds)) if i not in drop])
        if len(ds) == 0:
            raise InputError(f"{what}: every row has identical chosen and rejected completions: no preference to "
                             f"learn; check columns.chosen and columns.rejected")
    if stats is not None:
        stats[f"{spec.name}[{spec.split}]"] = {"rows": len(ds) + len(identical), "identical_dropped": len(identical),
                                               "first_identical_rows": identical[:10]}
    first = ds[0]
    if use_prompt and _is_messages(first["chosen"]) and isinstance(first["prompt"], str):
        raise InputError(
            f"dataset {spec.name}: column {cols.prompt!r} is a string but the completions are conversations; if the "
            "prompt is the leading turns of chosen/rejected (as in capybara-dpo), set columns.prompt: null")
    if not use_prompt:
        ds = ds.map(extract_prompt, desc=f"Extracting prompts of {spec.name}")
    if spec.fraction < 1.0:
        n = max(1, int(round(spec.fraction * len(ds))))
        ds = (ds.shuffle(seed=seed) if shuffle else ds).select(range(n))
    return ds.select_columns(["prompt", "chosen", "rejected", *[c for c in REFERENCE_COLUMNS if c in ds.column_names]])


REFERENCE_COLUMNS = ("ref_chosen_logps", "ref_rejected_logps")


def _reference_columns(ds, what: str) -> list[str]:
    """The precomputed reference log-likelihoods a dataset carries (TRL's column names; ``llm.reference``
    writes them): both or neither, finite numbers. The trainer then runs no reference forward."""
    import math

    have = [c for c in REFERENCE_COLUMNS if c in ds.column_names]
    if not have:
        return []
    if len(have) == 1:
        raise InputError(f"{what}: has {have[0]!r} but not {[c for c in REFERENCE_COLUMNS if c not in have][0]!r}; "
                         f"precomputed reference log-likelihoods need both columns (or neither)")
    for c in REFERENCE_COLUMNS:
        for i, v in enumerate(ds[c]):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"{what}: row {i}: {c} must be a finite number (a summed log-likelihood), got {v!r}")
    return list(REFERENCE_COLUMNS)


def build_split(specs: list[DatasetSpec], seed: int, shuffle: bool = True, stats: dict | None = None):
    """The mixture of ``specs``: each its fraction, concatenated, shuffled with ``seed``."""
    import datasets

    parts = [prepare_dataset(s, seed, shuffle, stats) for s in specs]
    formats = {_is_messages(p[0]["chosen"]) for p in parts}
    if len(formats) > 1:
        raise InputError("the datasets mix conversational and plain-text rows; use one format per recipe")
    if len({tuple(p.column_names) for p in parts}) > 1:
        raise InputError("some datasets carry precomputed reference log-likelihoods (ref_chosen_logps, "
                         "ref_rejected_logps) and others do not; give them to every dataset of the mixture or none")
    ds = parts[0] if len(parts) == 1 else datasets.concatenate_datasets(parts)
    if shuffle:
        ds = ds.shuffle(seed=seed)
    log.info("data: %d rows from %s", len(ds), ", ".join(f"{s.name}[{s.split}]x{s.fraction:g}" for s in specs))
    return ds


def build_data(data: DataSpec, seed: int, stats: dict | None = None):
    """(train, eval or None) datasets of a recipe; ``stats`` (if given) gets per-dataset row counts
    under "train" and "eval" (rows read, identical pairs dropped)."""
    if stats is not None:
        stats.setdefault("train", {})
        stats.setdefault("eval", {})
    train = build_split(data.train, seed, data.shuffle, stats["train"] if stats is not None else None)
    evaluation = build_split(data.eval, seed, False, stats["eval"] if stats is not None else None) if data.eval else None
    return train, evaluation


def is_conversational_dataset(ds) -> bool:
    return _is_messages(ds[0]["chosen"])
