"""The bench's checkpoint format: a folder.

    policy.safetensors   float32 tensors: normalizer/mean, normalizer/std, policy/hidden_<i>/kernel,
                         policy/hidden_<i>/bias; safetensors metadata holds the network config (JSON)
    value.safetensors    (optional) the PPO value network, for resuming training; not needed to act
    manifest.json        what the policy is: task, training steps, wall time, hardware, seed, returns
                         (docs/bench.md lists the fields)

No pickle anywhere: ``brax.io.model.save_params`` pickles and is not used."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

import numpy as np

from mpo.errors import FileFormatError

from .policy import PolicyConfig, check_params

FORMAT = "mpo-bench-policy/1"


def save_checkpoint(folder, params: Mapping[str, np.ndarray], config: PolicyConfig, manifest: Mapping | None = None,
                    value: Mapping[str, np.ndarray] | None = None) -> Path:
    """Write ``policy.safetensors`` (+ ``value.safetensors``) and ``manifest.json`` into ``folder``."""
    from safetensors.numpy import save_file

    from mpo.run_folder import atomic_path, write_json_atomic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    check_params(params, config)
    meta = {"format": FORMAT, "config": json.dumps(config.to_dict())}
    with atomic_path(folder / "policy.safetensors") as tmp:
        save_file({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in params.items()}, str(tmp), metadata=meta)
    if value:
        with atomic_path(folder / "value.safetensors") as tmp:
            save_file({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in value.items()}, str(tmp),
                      metadata={"format": FORMAT})
    doc = {"format": FORMAT, "policy": config.to_dict(), **(dict(manifest) if manifest else {})}
    write_json_atomic(folder / "manifest.json", doc)
    return folder


def load_checkpoint(path) -> tuple[dict[str, np.ndarray], PolicyConfig, dict]:
    """(params, config, manifest) from a checkpoint folder (or its policy.safetensors)."""
    from safetensors import safe_open

    path = Path(path)
    folder = path.parent if path.suffix == ".safetensors" else path
    file = folder / "policy.safetensors"
    if not file.is_file():
        raise FileFormatError(f"{folder}: no policy.safetensors here; a bench checkpoint is a folder with "
                              f"policy.safetensors and manifest.json (made by `mpo bench experts`)")
    try:
        with safe_open(str(file), framework="numpy") as f:
            meta = f.metadata() or {}
            params = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # safetensors raises its own error types
        raise FileFormatError(f"{file}: not a readable safetensors file ({e})") from None
    if meta.get("format") != FORMAT:
        raise FileFormatError(f"{file}: format {meta.get('format')!r}, expected {FORMAT!r}")
    try:
        config = PolicyConfig.from_dict(json.loads(meta["config"]))
    except (KeyError, json.JSONDecodeError, TypeError) as e:
        raise FileFormatError(f"{file}: metadata 'config' is missing or not JSON ({e})") from None
    check_params(params, config, str(file))
    manifest = {}
    if (folder / "manifest.json").is_file():
        try:
            manifest = json.loads((folder / "manifest.json").read_text())
        except json.JSONDecodeError as e:
            raise FileFormatError(f"{folder / 'manifest.json'}: not valid JSON ({e})") from None
    return params, config, manifest


def load_value(folder) -> dict[str, np.ndarray] | None:
    from safetensors.numpy import load_file

    file = Path(folder) / "value.safetensors"
    return load_file(str(file)) if file.is_file() else None
