"""What every run writes beside its outputs so that a number can be traced to how it was made."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any, Mapping

PACKAGES = ("mirror-po", "numpy", "array-api-compat", "torch", "transformers", "trl", "peft", "datasets",
            "accelerate", "jax", "jaxlib", "flax", "optax", "brax", "mujoco", "mujoco-mjx", "evosax", "alpaca-eval")


def versions(packages=PACKAGES) -> dict[str, str | None]:
    out = {"python": platform.python_version()}
    for p in packages:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out


def git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        if r.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=here, capture_output=True, text=True, timeout=5)
        return r.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def run_info(**extra: Any) -> dict:
    """Versions, commit, machine, command line and time, plus whatever the caller adds."""
    return {
        "time_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "argv": sys.argv,
        "git_commit": git_commit(),
        "machine": {"platform": platform.platform(), "processor": platform.machine(), "cpus": os.cpu_count()},
        "versions": versions(),
        **extra,
    }


def write_json_atomic(path, doc: Mapping[str, Any]) -> Path:
    """Write JSON to a temporary file and rename it, so no half-written file looks finished."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(doc, f, indent=1, allow_nan=False, default=str)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def check_same_recipe(run_dir, text: str) -> None:
    """Refuse to resume a run folder that holds a different recipe: ``run_dir/resolved_recipe.yaml``
    must equal ``text`` (the resolved recipe about to run) if it exists. The error names the folder
    and the first differing lines."""
    import difflib

    from .errors import ConfigError

    run_dir = Path(run_dir)
    prev = run_dir / "resolved_recipe.yaml"
    if prev.exists() and prev.read_text() != text:
        diff = [d for d in difflib.unified_diff(prev.read_text().splitlines(), text.splitlines(), lineterm="", n=0)
                if d[:1] in "+-" and not d.startswith(("+++", "---"))]
        raise ConfigError(f"{run_dir} holds a run of a different recipe ({'; '.join(diff[:4])}). Resume it with the "
                          f"same recipe, or write into another folder (output_dir=...)")
