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

import logging
from pathlib import Path

from mpo.errors import ConfigError, InputError

from .recipe import DatasetSpec, DataSpec

log = logging.getLogger("llm")

_BUILDERS = {".json": "json", ".jsonl": "json", ".parquet": "parquet", ".csv": "csv", ".arrow": "arrow"}


def _load_one(spec: DatasetSpec):
    import datasets

    path = Path(spec.name).expanduser()
    if path.is_file():
        builder = _BUILDERS.get(path.suffix)
        if builder is None:
            raise ConfigError(f"{spec.name}: unsupported data file type (use {', '.join(_BUILDERS)})")
        return datasets.load_dataset(builder, data_files={spec.split: str(path)}, split=spec.split)
    if path.is_dir():
        if (path / "dataset_info.json").exists() or (path / "state.json").exists() or (path / "dataset_dict.json").exists():
            ds = datasets.load_from_disk(str(path))
            if isinstance(ds, datasets.DatasetDict):
                if spec.split not in ds:
                    raise ConfigError(f"{spec.name}: no split {spec.split!r}; it has {', '.join(ds)}")
                ds = ds[spec.split]
            return ds
        return datasets.load_dataset(str(path), spec.config, split=spec.split)
    return datasets.load_dataset(spec.name, spec.config, split=spec.split, revision=spec.revision)


def _is_messages(x) -> bool:
    return isinstance(x, list) and all(isinstance(m, dict) and "role" in m and "content" in m for m in x)


def prepare_dataset(spec: DatasetSpec, seed: int, shuffle: bool = True):
    """One dataset as prompt/chosen/rejected, its fraction taken (shuffled with ``seed`` first)."""
    from trl.data_utils import extract_prompt

    ds = _load_one(spec)
    cols = spec.columns
    for role in ("chosen", "rejected"):
        if getattr(cols, role) not in ds.column_names:
            raise InputError(f"dataset {spec.name} ({spec.split}): no column {getattr(cols, role)!r} for the {role} "
                             f"completions; it has {', '.join(ds.column_names)} (set columns.{role})")
    use_prompt = cols.prompt is not None and cols.prompt in ds.column_names
    keep = {cols.chosen: "chosen", cols.rejected: "rejected"}
    if use_prompt:
        keep[cols.prompt] = "prompt"
    ds = ds.select_columns(list(keep))
    renames = {k: v for k, v in keep.items() if k != v}
    if renames:
        ds = ds.rename_columns(renames)
    if len(ds) == 0:
        raise InputError(f"dataset {spec.name} ({spec.split}) is empty")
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
    return ds.select_columns(["prompt", "chosen", "rejected"])


def build_split(specs: list[DatasetSpec], seed: int, shuffle: bool = True):
    """The mixture of ``specs``: each its fraction, concatenated, shuffled with ``seed``."""
    import datasets

    parts = [prepare_dataset(s, seed, shuffle) for s in specs]
    formats = {_is_messages(p[0]["chosen"]) for p in parts}
    if len(formats) > 1:
        raise InputError("the datasets mix conversational and plain-text rows; use one format per recipe")
    ds = parts[0] if len(parts) == 1 else datasets.concatenate_datasets(parts)
    if shuffle:
        ds = ds.shuffle(seed=seed)
    log.info("data: %d rows from %s", len(ds), ", ".join(f"{s.name}[{s.split}]x{s.fraction:g}" for s in specs))
    return ds


def build_data(data: DataSpec, seed: int):
    """(train, eval or None) datasets of a recipe."""
    train = build_split(data.train, seed, data.shuffle)
    evaluation = build_split(data.eval, seed, False) if data.eval else None
    return train, evaluation


def is_conversational_dataset(ds) -> bool:
    return _is_messages(ds[0]["chosen"])
