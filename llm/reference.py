"""Reference log-likelihoods of a preference dataset, computed once and shared by every run on it.

    info = precompute(recipe_path, overrides, data_in, data_out)   # writes data_out with two more columns

A reference log-likelihood depends only on the data and the start model (with LoRA, the reference is
the start model: the adapters disabled), not on the objective or the seed. TRL's
``precompute_ref_log_probs`` computes them once per run; a grid of objectives and seeds on one pool
would compute the same numbers once per cell. ``precompute`` computes them once with TRL's own code
(``MPOTrainer`` with ``precompute_ref_log_probs``, so the rows are tokenised, templated and truncated
exactly as a training run of ``recipe`` does it) and writes them as the columns ``ref_chosen_logps``
and ``ref_rejected_logps``; ``llm.data`` keeps those columns and ``MPOTrainer`` then runs no reference
forward. ``signature(recipe)`` says which runs may share them: the same start model, tokenizer, chat
template, truncation, layout (``training.shared_prompt``) and precision (bf16 autocast rounds the logits;
``training.lora_sum_fp32`` rounds them otherwise). With LoRA the start model is wrapped with the recipe's
adapter (B = 0: it adds nothing), so the reference runs through the same layers as the training run's.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from mpo.errors import InputError
from mpo.recipe import to_dict
from mpo.run_folder import write_text_atomic


def signature(r) -> str:
    """What the reference log-likelihoods of a validated LLM recipe's last stage depend on."""
    i = len(r.stages) - 1
    t = r.stage_training(i)
    doc = {"model": {k: v for k, v in to_dict(r.model).items() if k not in ("is_sft_checkpoint",)},
           "tokenizer": to_dict(r.tokenizer), "max_length": t.max_length,
           "truncation_mode": t.extra.get("truncation_mode", "keep_start"),
           "shared_prompt": t.shared_prompt,  # the layout: the last float32 digits of the log-likelihoods
           "precision": t.precision,  # bf16 autocast rounds the logits: other log-likelihoods than fp32
           "lora_sum_fp32": t.lora_sum_fp32 and t.precision != "fp32" and r.peft is not None}
    return json.dumps(doc, sort_keys=True)


def precompute(recipe, overrides, data_in: Path, data_out: Path) -> dict:
    """``data_in`` (JSON Lines) with the reference log-likelihoods of ``recipe``'s start model added, as
    ``data_out``; returns {rows, seconds, signature}."""
    import mpo
    from transformers import set_seed
    from trl import DPOConfig

    from .data import build_data
    from .model import load_model, load_tokenizer, lora_config
    from .recipe import load_recipe
    from .trainer import MPOTrainer

    r = load_recipe(recipe, [*overrides, f"data.train.0.name={data_in}", "data.shuffle=false"])
    if r.model.adapter is not None:
        raise InputError(f"{recipe}: model.adapter: the shared reference is the start model itself; a recipe that "
                         f"continues an adapter computes its own")
    t0 = time.perf_counter()
    set_seed(r.seed)
    tokenizer = load_tokenizer(r.tokenizer, r.model)
    train_ds, _ = build_data(r.data, r.seed)
    t = r.stage_training(len(r.stages) - 1)
    args = DPOConfig(output_dir=str(Path(data_out).parent / ".reference"), precompute_ref_log_probs=True,
                     precompute_ref_batch_size=t.per_device_train_batch_size, max_length=t.max_length,
                     per_device_train_batch_size=t.per_device_train_batch_size, use_cpu=t.use_cpu,
                     bf16=t.precision == "bf16", fp16=t.precision == "fp16", report_to="none", disable_tqdm=True,
                     **{k: v for k, v in t.extra.items() if k == "truncation_mode"})
    trainer = MPOTrainer(load_model(r.model), args=args, train_dataset=train_ds, processing_class=tokenizer,
                         peft_config=lora_config(r.peft) if r.peft is not None else None,
                         objective=mpo.objective("dpo"), shared_prompt=t.shared_prompt, lora_sum_fp32=t.lora_sum_fp32)
    ds = trainer.train_dataset
    rows = [json.loads(line) for line in Path(data_in).read_text(encoding="utf-8").splitlines() if line.strip()]
    if len(ds) != len(rows):  # the trainer dropped rows (a prompt filling max_length): no safe alignment
        raise InputError(f"{data_in}: {len(rows)} rows, but the trainer kept {len(ds)} (prompts longer than "
                         f"max_length {t.max_length}?); the reference log-likelihoods cannot be matched to rows")
    for row, c, j in zip(rows, ds["ref_chosen_logps"], ds["ref_rejected_logps"]):
        row["ref_chosen_logps"], row["ref_rejected_logps"] = float(c), float(j)
    write_text_atomic(data_out, "".join(json.dumps(x) + "\n" for x in rows))
    return {"rows": len(rows), "seconds": round(time.perf_counter() - t0, 2), "signature": signature(r)}
