"""Objective files: one JSON document that carries an objective (learned parameters included) from
the MuJoCo bench to an LLM recipe.

    {"format": "mpo-objective", "version": 1,
     "objective": {"name": ..., "params": {...}},   # Objective.to_dict()
     "metadata": {...}}                              # free-form: where and how it was found

JSON only: nothing is unpickled. The file is written to a temporary name and renamed, so a crash
never leaves a half-written file that looks finished.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from .errors import ConfigError, FileFormatError
from .inputs import first_non_finite
from .objectives import Objective, objective_from_dict
from .run_folder import write_json_atomic

FORMAT, VERSION = "mpo-objective", 1


def save_objective(obj: Objective, path, metadata: Mapping[str, Any] | None = None) -> Path:
    doc = {"format": FORMAT, "version": VERSION, "objective": obj.to_dict(), "metadata": dict(metadata or {})}
    return write_json_atomic(path, doc)


def read_objective_file(path) -> dict:
    """The whole document (objective and metadata), validated."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileFormatError(f"{path}: no such objective file") from None
    except IsADirectoryError:
        raise FileFormatError(f"{path}: is a folder; give the objective's .json file") from None
    except UnicodeDecodeError as e:
        raise FileFormatError(f"{path}: not UTF-8 text ({e.reason}); objective files are UTF-8 JSON") from None
    except json.JSONDecodeError as e:
        raise FileFormatError(f"{path}: not valid JSON ({e.msg} at line {e.lineno}); objective files are JSON") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise FileFormatError(f"{path}: not an objective file (expected \"format\": \"{FORMAT}\")")
    if doc.get("version") != VERSION:
        raise FileFormatError(f"{path}: objective file version {doc.get('version')!r}, this version reads {VERSION}")
    if "objective" not in doc:
        raise FileFormatError(f"{path}: missing the 'objective' entry")

    bad = first_non_finite(doc["objective"], "objective")
    if bad:  # Python's json reads NaN and Infinity; an objective made of them would train to NaN
        raise FileFormatError(f"{path}: {bad}: NaN or infinity; an objective file holds finite numbers only "
                              "(write it again with mpo.save_objective from a finite objective)")
    return doc


def load_objective(path) -> Objective:
    doc = read_objective_file(path)
    try:
        return objective_from_dict(doc["objective"])
    except (ConfigError, FileFormatError) as e:
        raise FileFormatError(f"{path}: {e}") from None
