"""Learned mirror maps as JSON files: ``{"format": ..., "<key>": [numbers], ...provenance}``, written
atomically and read back checked (never a pickle). Each map class names its format and its key:
``piecewise_map`` (phi_psi for AMPO), ``learned_maps`` (phi_theta for exact-Q PMD), ``pmd_sgd``
(the thesis's phi^-1 network for SGD PMD)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ConfigError


def write(path, fmt: str, key: str, values, **provenance) -> Path:
    from ..run_folder import write_text_atomic

    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{key}: expected a flat list of finite numbers, got shape {arr.shape}")
    path = Path(path)
    write_text_atomic(path, json.dumps({"format": fmt, key: arr.tolist(), **provenance}, indent=1) + "\n")
    return path


def read(path, fmt: str, key: str, check: Callable[[np.ndarray], str | None], writer: str) -> np.ndarray:
    """The numbers under ``key`` of a ``fmt`` map file; ``check(values)`` returns why they are wrong, or
    None. A missing, unreadable or wrong file is a ConfigError naming it (and ``writer``: what writes one)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{path}: mirror-map file not found ({writer} writes one)")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"{path}: not a JSON map file ({e})") from None
    if not isinstance(data, dict) or data.get("format") != fmt or not isinstance(data.get(key), list):
        raise ConfigError(f"{path}: expected a map file with \"format\": \"{fmt}\" and a list \"{key}\"")
    values = np.asarray([v if isinstance(v, (int, float)) and not isinstance(v, bool) else np.nan
                         for v in data[key]], dtype=np.float64)
    why = "not every entry is a finite number" if not np.all(np.isfinite(values)) else check(values)
    if why:
        raise ConfigError(f"{path}: {key}: {why}")
    return values
