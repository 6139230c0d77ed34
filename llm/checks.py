"""Checks of the LLM front ends' model inputs (``mpo train``, ``mpo eval generate``), before anything loads:

- ``check_model_source``: a local model folder exists, holds a ``config.json``, needs no code from the
  repository unless that was allowed, and stores its weights as safetensors;
- ``check_tokenizer_source``: a local tokenizer folder holds tokenizer files;
- ``check_adapter_folder``: a PEFT adapter folder with ``adapter_config.json`` and
  ``adapter_model.safetensors`` (pickled ``adapter_model.bin`` is refused: nothing is unpickled).

The checks every front end shares (names that become paths, readable UTF-8 files, ranges, finite
values) are ``mpo.inputs``. Imports only the standard library and ``mpo`` (cheap for the CLIs).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from mpo.errors import ConfigError, FileFormatError, InputError
from mpo.inputs import read_text

PICKLE_SUFFIXES = (".bin", ".pt", ".pth", ".pkl", ".pickle", ".ckpt")


# -- models and adapters -------------------------------------------------------------------------------


def looks_like_path(name: str) -> bool:
    """A name a user meant as a local path (a Hub id is ``name`` or ``owner/name``)."""
    return (name.startswith((".", "~", "/")) or os.sep in name and name.count("/") > 1 or name.endswith("/")
            or "\\" in name or Path(name).expanduser().exists())


def _pickled_only(folder: Path) -> list[str]:
    if any(folder.glob("*.safetensors")):
        return []
    return sorted(p.name for p in folder.iterdir() if p.is_file() and p.suffix in PICKLE_SUFFIXES
                  and not p.name.startswith(("training_args", "optimizer", "scheduler", "rng_state")))


PICKLE_FIX = ("this project loads weights only from safetensors files and never unpickles anything from disk. "
              "Where you trust the file, convert it once (load it, then save it with save_pretrained(..., "
              "safe_serialization=True) or safetensors' save_file) and point here at the converted folder")


def check_model_source(name_or_path: str, what: str, trust_remote_code: bool = False,
                       remote_fix: str = "set trust_remote_code if you trust that code") -> None:
    """A local model folder exists, has config.json, needs no remote code (unless allowed), is safetensors."""
    if not isinstance(name_or_path, str) or not name_or_path.strip():
        raise ConfigError(f"{what}: expected a Hub model id or a local folder, got {name_or_path!r}")
    from .shipped import is_shipped, weights_file

    if is_shipped(name_or_path) and not Path(name_or_path).exists():  # a model a package ships (llm.shipped)
        try:
            weights_file(name_or_path)
        except InputError as e:
            raise InputError(f"{what}: {e}") from None
        return
    p = Path(name_or_path).expanduser()
    if not p.exists():
        if looks_like_path(name_or_path):
            raise InputError(f"{what}: {name_or_path}: no such model folder; pass a folder written by "
                             f"save_pretrained (config.json + weights) or a Hub model id")
        return  # a Hub id: checked when it loads
    if not p.is_dir():
        raise InputError(f"{what}: {name_or_path} is a file; pass the model's folder (config.json + weights)")
    cfg = p / "config.json"
    if not cfg.is_file():
        raise FileFormatError(f"{what}: {name_or_path}: not a model folder (no config.json); pass a folder written "
                              f"by save_pretrained, or a Hub model id")
    try:
        doc = json.loads(read_text(cfg, what))
    except json.JSONDecodeError as e:
        raise FileFormatError(f"{what}: {cfg}: not valid JSON: {e}") from None
    if isinstance(doc, dict) and doc.get("auto_map") and not trust_remote_code and not _known_model_type(doc):
        raise ConfigError(f"{what}: {name_or_path} needs code from the model repository (config.json has auto_map "
                          f"and model_type {doc.get('model_type')!r}, which transformers does not know). Read that "
                          f"code first; then {remote_fix}, or use a model transformers supports natively")
    pickled = _pickled_only(p)
    if pickled:
        raise FileFormatError(f"{what}: {name_or_path} stores its weights only as pickles ({', '.join(pickled[:3])}); "
                              + PICKLE_FIX)


def check_tokenizer_source(name_or_path: str, what: str) -> None:
    """A local tokenizer folder exists and holds tokenizer files (a Hub id is checked when it loads)."""
    p = Path(name_or_path).expanduser()
    if not p.exists():
        if looks_like_path(name_or_path):
            raise InputError(f"{what}: {name_or_path}: no such tokenizer folder; pass a folder written by the "
                             f"tokenizer's save_pretrained, or a Hub id")
        return
    if not p.is_dir():
        raise InputError(f"{what}: {name_or_path} is a file; pass the tokenizer's folder")
    if not any((p / f).is_file() for f in ("tokenizer_config.json", "tokenizer.json", "tokenizer.model",
                                           "vocab.json", "config.json")):
        raise FileFormatError(f"{what}: {name_or_path}: no tokenizer files (tokenizer_config.json, tokenizer.json); "
                              f"pass a folder written by the tokenizer's save_pretrained")


def _known_model_type(doc: dict) -> bool:
    try:
        from transformers import CONFIG_MAPPING
    except ImportError:  # transformers missing: the load will say so
        return True
    return doc.get("model_type") in CONFIG_MAPPING


def check_adapter_folder(path, what: str) -> Path:
    """A PEFT adapter folder: adapter_config.json and adapter_model.safetensors (a pickle is refused)."""
    p = Path(path).expanduser()
    if not p.is_dir():
        raise InputError(f"{what}: {path}: no such adapter folder (a folder written by PEFT's save_pretrained, "
                         f"e.g. RUN_DIR/adapter)" if not p.exists() else
                         f"{what}: {path} is a file; pass the adapter's folder (adapter_config.json + "
                         f"adapter_model.safetensors)")
    if not (p / "adapter_config.json").is_file():
        raise FileFormatError(f"{what}: {path}: no adapter_config.json; pass a folder written by PEFT's save_pretrained")
    if not (p / "adapter_model.safetensors").is_file():
        pickled = sorted(x.name for x in p.iterdir() if x.suffix in PICKLE_SUFFIXES)
        if pickled:
            raise FileFormatError(f"{what}: {path} stores the adapter only as a pickle ({', '.join(pickled[:3])}); "
                                  + PICKLE_FIX)
        raise FileFormatError(f"{what}: {path}: no adapter_model.safetensors; pass a folder written by PEFT's "
                              f"save_pretrained")
    return p


def unmatched_target_modules(module_names, target_modules) -> list[str]:
    """The entries of a LoRA ``target_modules`` that no module name matches, as PEFT matches them: a list
    entry matches a name equal to it or ending in ``.entry``; a string is a regular expression that must
    match a whole name; "all-linear" matches by type, so it is never unmatched."""
    import re

    names = list(module_names)
    if target_modules == "all-linear":
        return []
    if isinstance(target_modules, str):
        return [] if any(re.fullmatch(target_modules, n) for n in names) else [target_modules]
    return [t for t in target_modules if not any(n == t or n.endswith("." + t) for n in names)]


def check_target_modules(model, target_modules, what: str) -> None:
    """Every LoRA target names modules of ``model`` (PEFT refuses when none matches, with a traceback, and
    ignores the entries that match nothing when others do: a typo trains silently without its layers)."""
    import torch

    names = [n for n, _ in model.named_modules()]
    missing = unmatched_target_modules(names, target_modules)
    if missing:
        linear = sorted({n.rsplit(".", 1)[-1] for n, m in model.named_modules() if isinstance(m, torch.nn.Linear)})
        raise ConfigError(f"{what}: {', '.join(map(repr, missing))} match{'es' if len(missing) == 1 else ''} no module "
                          f"of the model; its linear layers are {', '.join(linear)} (or write all-linear)")


def meta_model(folder: str, trust_remote_code: bool = False):
    """The model of a local folder built on the meta device (no weights read, no memory): its module names."""
    import torch
    from transformers import AutoConfig, AutoModelForCausalLM

    cfg = AutoConfig.from_pretrained(folder, trust_remote_code=trust_remote_code)
    with torch.device("meta"):
        return AutoModelForCausalLM.from_config(cfg, trust_remote_code=trust_remote_code)
