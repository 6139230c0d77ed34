"""Helpers for the LLM tests: a tiny model and tokenizer saved to a folder (so recipes can name them
by path, as they name Hub models), preference data written to JSON lines, and tiny recipes.

Built on tests/tiny_lm.py; nothing is downloaded.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml

import tiny_lm

ROOT = Path(__file__).resolve().parents[1]

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("HF_HUB_DISABLE_TELEMETRY", "1")
os.environ.setdefault("TQDM_DISABLE", "1")


def save_tiny_model(folder: Path, seed: int = 0, hidden: int = 64, layers: int = 2) -> Path:
    """tiny_lm's tokenizer and random Llama, saved with save_pretrained (loadable by path)."""
    folder = Path(folder)
    if not (folder / "config.json").exists():
        tok = tiny_lm.tiny_tokenizer()
        model = tiny_lm.tiny_llama(tok, seed=seed, hidden=hidden, layers=layers)
        model.save_pretrained(folder)
        tok.save_pretrained(folder)
    return folder


def write_rows(path: Path, n: int = 64, seed: int = 0, conversational: bool = False) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        for row in tiny_lm.preference_rows(n, seed=seed, conversational=conversational):
            f.write(json.dumps(row) + "\n")
    return path


def write_implicit_prompt_rows(path: Path, n: int = 64, seed: int = 0) -> Path:
    """The dpo-mix-7k layout: no prompt column; chosen and rejected are whole conversations."""
    path = Path(path)
    with open(path, "w") as f:
        for row in tiny_lm.preference_rows(n, seed=seed, conversational=True):
            f.write(json.dumps({"chosen": row["prompt"] + row["chosen"], "rejected": row["prompt"] + row["rejected"],
                                "chosen_rating": 5, "rejected_rating": 1}) + "\n")
    return path


def tiny_recipe(model_dir: Path, data_path: Path, out: Path, objective: dict, stages: list[dict], **extra) -> dict:
    """A recipe dict sized for CPU: small LoRA, batch 8, fp32, no gradient checkpointing."""
    r = {
        "kind": "llm",
        "name": Path(out).name,
        "model": {"name_or_path": str(model_dir), "dtype": "float32"},
        "peft": {"r": 8, "lora_alpha": 16, "lora_dropout": 0.0},
        "data": {"train": [{"name": str(data_path), "split": "train"}]},
        "objective": objective,
        "stages": stages,
        "training": {"per_device_train_batch_size": 8, "gradient_accumulation_steps": 1, "max_length": 64,
                     "gradient_checkpointing": False, "precision": "fp32", "lr_scheduler_type": "constant",
                     "warmup_ratio": 0.0, "logging_steps": 5, "save_steps": 10, "use_cpu": True},
        "output_dir": str(out),
        "seed": 0,
    }
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(r.get(k), dict):
            r[k] = {**r[k], **v}
        else:
            r[k] = v
    return r


def write_recipe(path: Path, recipe: dict) -> Path:
    path = Path(path)
    path.write_text(yaml.safe_dump(recipe, sort_keys=False))
    return path


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """Tiny models run fastest on one thread, and on a shared 2-core machine two threads per process
    oversubscribe the cores (measured: a tiny-Llama step 30x slower). Restored after the module."""
    try:
        import torch
    except ImportError:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
