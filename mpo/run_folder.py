"""The run folder every command writes, and the small pieces every run uses: one copy of each.

Lifecycle (``RunFolder``):

    folder = RunFolder(output_dir)
    if folder.start(resolved_yaml, kind="bench-run", recipe=source, seed=seed):   # False: finished already
        ... work, writing files with folder.write_json / folder.write_text (atomic) ...
        folder.finish(summary=...)                                                   # DONE, last

``start`` refuses a folder that holds a different recipe (naming the key paths that differ), writes
``resolved_recipe.yaml`` and ``run.json`` (``mpo.provenance.run_info``: versions, seed, commit,
machine) and returns False when the folder is finished already. It is ``check`` (refuse or skip,
writing nothing) then ``describe`` (the two files), which a run that validates its inputs first (the
LLM trainer) calls apart. ``DONE`` is one JSON format
everywhere (a run, a bench cell, an LLM stage): ``{"status": "finished", "time_utc": ..., ...}``;
``mark_failed`` writes ``FAILED`` with the reason and removes any ``DONE``, so nothing half-done
looks finished. Every file is written to a temporary name in the same folder and renamed.

``mean_se`` (``mpo.statistics``) is the one mean and standard error.
"""

from __future__ import annotations

import logging

import contextlib
import datetime as _dt
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterator, Mapping

from .errors import ConfigError
from .yaml_text import yaml_load


# -- atomic writes ------------------------------------------------------------------------------------


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed onto ``path`` if the block succeeds, removed if not."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def temporary_dir(final, clear: bool = True) -> Path:
    """The folder ``final`` is written under before ``replace_dir`` moves it into place: a hidden sibling
    with a fixed name (the same on every process of a distributed run), emptied first unless ``clear`` is
    false (the other processes of such a run leave the clearing to the main one)."""
    final = Path(final)
    tmp = final.with_name(f".{final.name}.tmp")
    if clear:
        shutil.rmtree(tmp, ignore_errors=True)
    return tmp


def replace_dir(tmp, final, keep_existing: bool = False) -> Path:
    """Move the fully written folder ``tmp`` onto ``final`` by renames, so a reader sees the old folder or
    the new one, never half of one. An existing ``final`` is moved aside and removed after, or, with
    ``keep_existing``, kept and ``tmp`` removed (another process finished the same work first)."""
    tmp, final = Path(tmp), Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    if final.exists():
        if keep_existing:
            shutil.rmtree(tmp, ignore_errors=True)
            return final
        old = final.with_name(f".{final.name}.old-{os.getpid()}")
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
        return final
    try:
        os.replace(tmp, final)
    except OSError:  # created meanwhile by another process (a non-empty folder cannot be replaced)
        if not keep_existing or not final.exists():
            raise
        shutil.rmtree(tmp, ignore_errors=True)
    return final


def write_text_atomic(path, text: str) -> Path:
    """UTF-8 text, written to a temporary file and renamed."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def json_safe(value):
    """Plain JSON values, recursively: numpy scalars and arrays to Python, NaN to None (missing), and
    +-infinity to the strings "inf" and "-inf" (a bound that does not exist is not a missing number)."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return json_safe(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def write_json_atomic(path, doc: Mapping[str, Any]) -> Path:
    """JSON (no NaN or infinity: ``allow_nan=False``), written to a temporary file and renamed."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(doc, f, indent=1, allow_nan=False, default=str)
            f.write("\n")
    return Path(path)


# -- DONE and FAILED ----------------------------------------------------------------------------------------


DONE, FAILED = "DONE", "FAILED"  # the two markers a run folder ends with, one or the other


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def mark_done(folder, **summary) -> Path:
    """``folder/DONE``: the one finished marker (JSON), written last."""
    (Path(folder) / FAILED).unlink(missing_ok=True)
    return write_json_atomic(Path(folder) / DONE, {"status": "finished", "time_utc": _now(), **summary})


def mark_failed(folder, reason: str, **where) -> Path:
    """``folder/FAILED`` with the reason; any ``DONE`` is removed, so the folder never looks finished."""
    (Path(folder) / DONE).unlink(missing_ok=True)
    return write_json_atomic(Path(folder) / FAILED, {"status": "failed", "time_utc": _now(), "reason": reason, **where})


def is_done(folder) -> bool:
    return (Path(folder) / DONE).is_file()


def read_done(folder) -> dict | None:
    """The DONE record, or None if the folder is not finished (an older plain-text DONE reads as {})."""
    p = Path(folder) / DONE
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text())
    except ValueError:
        return {}
    return doc if isinstance(doc, dict) else {}


def read_failed(folder) -> dict | None:
    """The FAILED record (its ``reason`` and where it happened), or None if the folder did not fail; a
    marker that cannot be read is still a failure ({"reason": ""})."""
    p = Path(folder) / FAILED
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError):
        return {"reason": ""}
    return doc if isinstance(doc, dict) else {"reason": ""}


# -- the same recipe, or a refusal ------------------------------------------------------------------------


def differing_keys(old: Any, new: Any, where: str = "") -> list[str]:
    """Key paths where two parsed recipes differ, e.g. ``['network.kappa: 0.1 -> 0.2']``."""
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        out = []
        for k in list(old) + [k for k in new if k not in old]:
            sub = f"{where}.{k}" if where else str(k)
            if k not in new:
                out.append(f"{sub}: removed")
            elif k not in old:
                out.append(f"{sub}: added")
            else:
                out += differing_keys(old[k], new[k], sub)
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [d for i, (a, b) in enumerate(zip(old, new)) for d in differing_keys(a, b, f"{where}.{i}")]
    return [] if old == new else [f"{where or 'recipe'}: {old!r} -> {new!r}"]


def check_same_recipe(run_dir, text: str) -> None:
    """Refuse a run folder whose ``resolved_recipe.yaml`` differs from ``text`` (the resolved recipe about to
    run), naming the key paths that differ."""

    prev = Path(run_dir) / "resolved_recipe.yaml"
    if prev.exists() and prev.read_text() != text:
        diff = differing_keys(yaml_load(prev.read_text()), yaml_load(text)) or ["the text differs"]
        more = f" and {len(diff) - 5} more" if len(diff) > 5 else ""
        raise ConfigError(f"{run_dir} holds a run of a different recipe ({'; '.join(diff[:5])}{more}). Resume it "
                          f"with the same recipe, or write into another folder (output_dir=...)")


class RunFolder:
    """A run's folder: ``start``, atomic writes, ``finish`` (see the module docstring)."""

    def __init__(self, path):
        self.path = Path(path)

    def start(self, recipe_text: str, **info) -> bool:
        """``check``, then ``describe``; False if the folder holds this recipe's finished run already."""
        if not self.check(recipe_text):
            return False
        self.describe(recipe_text, **info)
        return True

    def check(self, recipe_text: str) -> bool:
        """Refuse a different recipe (naming the differing keys); False (and a log line saying so) if the
        folder holds this recipe's finished run already. Writes nothing."""
        check_same_recipe(self.path, recipe_text)
        if is_done(self.path):
            logging.getLogger("mpo").info("%s is complete already (remove it or choose another output_dir to run "
                                          "again)", self.path)
            return False
        return True

    def describe(self, recipe_text: str, **info) -> None:
        """Create the folder and write the resolved recipe and ``run.json`` (versions, machine, ``info``)."""
        from .provenance import run_info

        self.path.mkdir(parents=True, exist_ok=True)
        self.write_text("resolved_recipe.yaml", recipe_text)
        self.write_json("run.json", run_info(**info))

    def file(self, name: str) -> Path:
        return self.path / name

    def write_json(self, name: str, doc: Mapping[str, Any]) -> Path:
        return write_json_atomic(self.path / name, doc)

    def write_text(self, name: str, text: str) -> Path:
        return write_text_atomic(self.path / name, text)

    def finish(self, **summary) -> Path:
        return mark_done(self.path, **summary)

    def fail(self, reason: str, **where) -> Path:
        return mark_failed(self.path, reason, **where)

    @property
    def done(self) -> bool:
        return is_done(self.path)
