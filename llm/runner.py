"""``mpo train``: run a recipe's stages into a run folder, resumable after an interruption.

Run folder (``output_dir``; layout documented in docs/llm.md, read by ``mpo eval generate --run``)::

    RUN_DIR/resolved_recipe.yaml   the recipe as validated (bases merged, overrides applied, defaults filled)
    RUN_DIR/run.json               model + tokenizer records, objectives, stages, seed, versions; "status"
    RUN_DIR/metrics.jsonl          one JSON line per log step: stage, step, loss, rewards/*, objective/*
    RUN_DIR/tokenizer/             the tokenizer, chat template included
    RUN_DIR/stages/<i>-<name>/checkpoints/checkpoint-<step>/   Trainer checkpoints (resume)
    RUN_DIR/stages/<i>-<name>/adapter/ + DONE                  each finished stage
    RUN_DIR/adapter/               the final LoRA adapter (RUN_DIR/model/ for full fine-tuning)
    RUN_DIR/DONE                   written last: the run is complete
    RUN_DIR/FAILED                 instead of DONE when a loss or gradient norm became non-finite

Folders are written under a temporary name and renamed; run.json and DONE markers are written
atomically. A run folder without ``DONE`` is unfinished: running the same recipe again resumes it
(finished stages are skipped, the interrupted one continues from its last complete checkpoint).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import os
import shutil
from pathlib import Path

from mpo.errors import ConfigError, NonFiniteError, nearest
from mpo.inputs import read_text
from mpo.provenance import run_info
from mpo.recipe import dump_yaml
from mpo.run_folder import (FAILED, RunFolder, is_done, mark_done, mark_failed, read_done, read_failed, replace_dir,
                            temporary_dir, write_json_atomic, write_text_atomic)

from . import hf, shipped
from .model import REMOTE_FIX
from .checks import check_adapter_folder, check_model_source, check_target_modules, check_tokenizer_source, meta_model
from .recipe import CHAT_TEMPLATES, LLMRecipe, load_recipe, resolved

log = logging.getLogger("llm")

CHECKPOINT_COMPLETE = "trainer_state.json"  # the Trainer writes it last into a checkpoint folder


# ---------------------------------------------------------------------------------------------------
# Small file helpers
# ---------------------------------------------------------------------------------------------------


def last_complete_checkpoint(folder: Path) -> Path | None:
    """The newest ``checkpoint-<step>`` in ``folder`` that the Trainer finished writing."""
    if not folder.is_dir():
        return None
    found = []
    for p in folder.iterdir():
        if p.is_dir() and p.name.startswith("checkpoint-") and p.name[11:].isdigit() and (p / CHECKPOINT_COMPLETE).exists():
            found.append((int(p.name[11:]), p))
    return max(found)[1] if found else None


class MetricsLog:
    """Appends every Trainer log to RUN_DIR/metrics.jsonl, tagged with the stage (main process only)."""

    def __init__(self, path: Path, stage: str, index: int, enabled: bool = True):
        from transformers import TrainerCallback

        self.path, self.stage, self.index, self.enabled = path, stage, index, enabled
        outer = self

        class _Callback(TrainerCallback):
            def on_log(self, args, state, control, logs=None, **kwargs):
                if outer.enabled and logs:
                    row = {"stage": outer.stage, "stage_index": outer.index, "step": state.global_step,
                           "max_steps": state.max_steps, **logs}
                    with open(outer.path, "a") as f:
                        f.write(json.dumps(row, default=float) + "\n")

        self.callback = _Callback()

    def drop_after(self, step: int):
        """Forget this stage's lines past ``step`` (they are logged again after a resume)."""
        if not (self.enabled and self.path.exists()):
            return
        keep = []
        for line in self.path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut by the interruption
            if row.get("stage_index") == self.index and row.get("step", 0) > step:
                continue
            if row.get("stage_index", -1) > self.index:
                continue
            keep.append(line)
        write_text_atomic(self.path, "".join(x + "\n" for x in keep))


# ---------------------------------------------------------------------------------------------------
# Training arguments
# ---------------------------------------------------------------------------------------------------


def dpo_config(r: LLMRecipe, i: int, stage_dir: Path, has_eval: bool):
    """The DPOConfig of stage ``i``; unknown ``training.extra`` keys fail here, before any model loads."""
    from trl import DPOConfig

    st, t = r.stages[i], r.stage_training(i)
    obj = r.stage_objective(i)
    names = {f.name for f in dataclasses.fields(DPOConfig)}
    ckpt_key = "activation_checkpointing" if "activation_checkpointing" in names else "gradient_checkpointing"
    kw = dict(
        output_dir=str(stage_dir / "checkpoints"), num_train_epochs=st.epochs, max_steps=st.max_steps,
        learning_rate=st.learning_rate, per_device_train_batch_size=t.per_device_train_batch_size,
        per_device_eval_batch_size=t.per_device_eval_batch_size,
        gradient_accumulation_steps=t.gradient_accumulation_steps, max_length=t.max_length,
        bf16=t.precision == "bf16", fp16=t.precision == "fp16", optim=t.optim, lr_scheduler_type=t.lr_scheduler_type,
        warmup_steps=t.warmup_ratio, weight_decay=t.weight_decay, max_grad_norm=t.max_grad_norm,
        logging_steps=t.logging_steps, save_strategy="steps", save_steps=t.save_steps,
        save_total_limit=t.save_total_limit,
        eval_strategy="steps" if (has_eval and t.eval_steps) else "no", eval_steps=t.eval_steps,
        precompute_ref_log_probs=t.precompute_ref_log_probs and obj.needs_reference,
        dataloader_num_workers=t.dataloader_num_workers, report_to=t.report_to or "none", use_cpu=t.use_cpu,
        seed=r.seed, data_seed=r.seed, beta=obj.beta if obj.beta is not None else 0.1, dataset_num_proc=r.data.num_proc,
        run_name=f"{r.name}/{st.name}",
    )
    kw[ckpt_key] = t.gradient_checkpointing
    if t.gradient_checkpointing:
        kw[f"{ckpt_key}_kwargs"] = {"use_reentrant": False}
    for k, v in t.extra.items():
        if k not in names:
            raise ConfigError(f"stages.{i}.training.extra.{k}: not a DPOConfig/TrainingArguments field.{nearest(k, names)}")
        if k in ("loss_type", "loss_weights", "ld_alpha", "f_divergence_type", "use_weighting"):
            raise ConfigError(f"training.extra.{k}: the loss comes from the objective; remove {k}")
        kw[k] = v
    try:
        return DPOConfig(**kw)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"stages.{i} ({st.name}): invalid training arguments: {e}") from None


# ---------------------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------------------


@dataclasses.dataclass
class LLMRun:
    """What every stage of a run reads, made once by ``prepare`` (the heavy stack loaded, the data built
    and checked, the run folder described)."""

    r: LLMRecipe
    run_dir: Path
    stage_dirs: list
    objectives: list
    configs: list  # each stage's DPOConfig
    state: object  # accelerate's PartialState
    tokenizer: object
    train_ds: object
    eval_ds: object
    info: dict  # run.json's entries while it runs

    @property
    def main(self) -> bool:
        return self.state.is_main_process


def train(recipe: LLMRecipe | str | os.PathLike, overrides: list[str] = (), source: str | None = None,
          callbacks: list = (), show_progress: bool = True) -> Path:
    """Run every stage of ``recipe`` (a validated recipe or a recipe file); returns the run folder.
    ``show_progress`` false: no per-run progress bar or printed logs (metrics.jsonl has them), for callers
    that run many (the name every long-running function of the project uses for this switch)."""
    if not isinstance(recipe, LLMRecipe):
        source = source or str(recipe)
        recipe = load_recipe(recipe, overrides)
    elif overrides:
        raise ConfigError("train(): overrides apply to a recipe file; apply them before validating a recipe object")
    r = resolved(recipe, source)
    folder = RunFolder(r.output_dir)
    # A finished run returns here, before torch, transformers or TRL are imported.
    if not folder.check(dump_yaml(r)):
        return folder.path
    refuse_failed(folder.path)
    preflight(r, source)  # model, tokenizer, adapter and chat template files: before anything heavy loads

    run = prepare(r, folder)
    model = start_model(r)
    summaries = []
    for i in range(len(r.stages)):
        model, summary = train_stage(run, i, model, callbacks, show_progress)
        summaries.append(summary)
    finish(run, summaries)
    return run.run_dir


def prepare(r: LLMRecipe, folder: RunFolder) -> LLMRun:
    """Everything validated; the heavy stack loads: each stage's training arguments, the tokenizer and the
    data (checked before the run folder is written, so bad rows leave nothing behind), then run.json."""
    from accelerate import PartialState
    from transformers import set_seed

    from .data import build_data, is_conversational_dataset
    from .model import load_tokenizer, model_record

    run_dir = folder.path
    stage_dirs = [run_dir / "stages" / r.stage_dir_name(i) for i in range(len(r.stages))]
    objectives = [r.stage_objective(i) for i in range(len(r.stages))]
    # Bad training arguments fail now, before data or weights load. The configs also set up the
    # distributed state (under accelerate launch / torchrun), so they come before any rank check; the
    # first one stays alive while the model loads, which lets DeepSpeed ZeRO-3 partition it as it loads.
    configs = [dpo_config(r, i, stage_dirs[i], bool(r.data.eval)) for i in range(len(r.stages))]
    state = PartialState()
    warn_if_bf16_is_emulated(r, configs)

    set_seed(r.seed)
    tokenizer = load_tokenizer(r.tokenizer, r.model)
    data_stats: dict = {}
    train_ds, eval_ds = build_data(r.data, r.seed, data_stats)
    if is_conversational_dataset(train_ds) and tokenizer.chat_template is None:
        raise ConfigError("tokenizer.chat_template: the data is conversational but the tokenizer has no chat "
                          "template; set tokenizer.chat_template (zephyr, chatml, a Jinja string or a .jinja file)")

    record = model_record(r, tokenizer.chat_template)
    dropped = sum(d["identical_dropped"] for part in data_stats.values() for d in part.values())
    info = {**record, "name": r.name, "seed": r.seed, "status": "running",
            "processes": state.num_processes,  # the data-parallel world: each step's global batch is split over it
            "objectives": {r.stages[i].name: objectives[i].to_dict() for i in range(len(r.stages))},
            "stages": [{"name": s.name, "kind": s.kind, "dir": str(stage_dirs[i].relative_to(run_dir))}
                       for i, s in enumerate(r.stages)],
            "weights": "adapter" if r.peft is not None else "model",
            "datasets": [d.name for d in r.data.train],  # the training mixture's names (mpo eval report's labels)
            "data": {"train_rows": len(train_ds), "eval_rows": len(eval_ds) if eval_ds is not None else 0,
                     "identical_pairs_dropped": dropped, "datasets": data_stats}}
    if state.is_main_process:
        folder.describe(dump_yaml(r), command="train", **info)  # only now: bad rows have left nothing behind
        tok_dir = run_dir / "tokenizer"
        tmp = temporary_dir(tok_dir)
        tokenizer.save_pretrained(str(tmp))
        replace_dir(tmp, tok_dir)
    return LLMRun(r, run_dir, stage_dirs, objectives, configs, state, tokenizer, train_ds, eval_ds, info)


def warn_if_bf16_is_emulated(r: LLMRecipe, configs) -> None:
    """bf16 autocast on a CPU without bf16 instructions (AVX512-BF16, AMX) is emulated: say so, since
    fp32 may then be the faster choice (on a CPU that has them, bf16 trained SmolLM2 about 2x faster)."""
    from mpo.provenance import cpu_flags

    on_cpu = [i for i, c in enumerate(configs) if c.bf16 and c.device.type == "cpu"]
    if on_cpu and not cpu_flags() & {"avx512_bf16", "amx_bf16"}:
        log.warning("%s: training.precision bf16 on a CPU without bf16 instructions (avx512_bf16, amx_bf16): "
                    "it is emulated and may be slower than fp32; training.precision=fp32 to compare",
                    ", ".join(r.stage_dir_name(i) for i in on_cpu))


def start_model(r: LLMRecipe):
    """The model the first stage starts from: the base model, with the recipe's adapter if it names one."""
    from .model import load_model

    model = load_model(r.model)
    if r.peft is not None and r.model.adapter is None:
        check_target_modules(model, r.peft.target_modules, "peft.target_modules")
    if r.model.adapter is not None:
        from peft import PeftModel

        model = PeftModel.from_pretrained(model, r.model.adapter, is_trainable=True)
    return model


def train_stage(run: LLMRun, i: int, model, callbacks=(), show_progress: bool = True):
    """Stage ``i`` from ``model`` (loaded from its folder if it finished earlier, resumed from its last
    complete checkpoint if it was interrupted); returns (the model it leaves, its DONE summary)."""
    from accelerate.utils import is_peft_model

    from .model import lora_config
    from .trainer import MPOTrainer

    r, st, sdir = run.r, run.r.stages[i], run.stage_dirs[i]
    if is_done(sdir):
        log.info("stage %s: finished earlier, loading its result", st.name)
        return _load_stage_result(model, sdir, r), read_done(sdir)
    obj, args = run.objectives[i], run.configs[i]
    mlog = MetricsLog(run.run_dir / "metrics.jsonl", st.name, i, enabled=run.main)
    resume = last_complete_checkpoint(sdir / "checkpoints")
    step = None
    if resume is not None:
        step = json.loads((resume / CHECKPOINT_COMPLETE).read_text()).get("global_step", 0)
        log.info("stage %s: resuming from %s", st.name, resume)
        mlog.drop_after(step)
    else:
        mlog.drop_after(-1)  # a stage restarted from scratch logs afresh
    peft_config = lora_config(r.peft) if (r.peft is not None and not is_peft_model(model)) else None
    ref_model = None
    if r.peft is None and obj.needs_reference and not args.precompute_ref_log_probs:
        ref_model = copy.deepcopy(model).eval()  # full fine-tuning: the model as this stage starts
        for p in ref_model.parameters():
            p.requires_grad_(False)
    log.info("stage %d/%d %s: objective %s", i + 1, len(r.stages), st.name, obj.describe())
    trainer = MPOTrainer(model, ref_model=ref_model, args=args, train_dataset=run.train_ds, eval_dataset=run.eval_ds,
                         processing_class=run.tokenizer, peft_config=peft_config,
                         callbacks=[mlog.callback, *callbacks], objective=obj,
                         shared_prompt=r.stage_training(i).shared_prompt,
                         lora_sum_fp32=r.stage_training(i).lora_sum_fp32)
    if not show_progress:
        from transformers.trainer_callback import PrinterCallback, ProgressCallback

        trainer.remove_callback(PrinterCallback)
        trainer.remove_callback(ProgressCallback)
    try:
        trainer.train(resume_from_checkpoint=str(resume) if resume is not None else None)
    except NonFiniteError as e:
        if run.main:
            record_failure(run.run_dir, run.info, st.name, i, trainer.state.global_step + 1, str(e))
        raise
    model = trainer.model
    if is_peft_model(model) and "ref" in model.peft_config:
        model.delete_adapter("ref")  # the reference copy of this stage; the next stage makes its own
    totals = trainer.stage_totals()  # the whole stage, also when it was resumed
    summary = {"stage": st.name, "global_step": trainer.state.global_step, "max_steps": trainer.state.max_steps,
               "train_loss": trainer.stage_train_loss(), "objective": obj.to_dict(),
               "reference_forward_passes": totals["reference_forward_passes"],
               "resumed_from_step": step if resume is not None else None}
    if run.eval_ds is not None:
        summary["eval"] = trainer.evaluate()
    trainer.remove_lora_sum_hooks()  # the next stage hooks its model if it asks for it
    _save_weights(trainer, sdir / ("adapter" if r.peft is not None else "model"), run.main)
    if run.main:
        mark_done(sdir, **summary)
    run.state.wait_for_everyone()
    del trainer
    return model, summary


def finish(run: LLMRun, summaries: list) -> None:
    """The last stage's weights as the run's, run.json "done", then DONE."""
    final = run.run_dir / ("adapter" if run.r.peft is not None else "model")
    if run.main:
        last = run.stage_dirs[-1] / final.name
        tmp = temporary_dir(final)
        shutil.copytree(last, tmp)
        replace_dir(tmp, final)
        write_json_atomic(run.run_dir / "run.json", run_info(command="train", **{**run.info, "status": "done",
                                                                                 "stages_done": summaries}))
        mark_done(run.run_dir, stages=[s["stage"] for s in summaries])
    run.state.wait_for_everyone()
    log.info("run complete: %s", run.run_dir)


# ---------------------------------------------------------------------------------------------------
# Checks before the run, and a failed run
# ---------------------------------------------------------------------------------------------------

def preflight(r: LLMRecipe, source: str | None = None) -> None:
    """The files a run reads, checked before anything heavy loads (``llm.checks``)."""
    at = f"{source}: " if source else ""
    check_model_source(r.model.name_or_path, f"{at}model.name_or_path", r.model.trust_remote_code,
                       remote_fix="set model.trust_remote_code: true")
    if r.tokenizer.name_or_path:
        check_tokenizer_source(r.tokenizer.name_or_path, f"{at}tokenizer.name_or_path")
    if r.model.adapter is not None:
        check_adapter_folder(r.model.adapter, f"{at}model.adapter")
    if r.peft is not None and r.model.adapter is None and r.peft.target_modules != "all-linear":
        folder = shipped.resolve(r.model.name_or_path)
        if Path(folder).is_dir():  # a Hub id is checked once it has loaded (train)
            check_target_modules(meta_model(folder, r.model.trust_remote_code), r.peft.target_modules,
                                 f"{at}peft.target_modules")
    t = r.tokenizer.chat_template
    if t is not None and t != "model" and t not in CHAT_TEMPLATES and "{%" not in t and "{{" not in t:
        read_text(t, f"{at}tokenizer.chat_template")


def refuse_failed(run_dir: Path) -> None:
    """A run folder marked FAILED is not resumed (it would fail again) nor taken for a finished run."""
    failed = read_failed(run_dir)
    if failed is not None:
        why, marker = str(failed.get("reason", "")), run_dir / FAILED
        raise ConfigError(f"{marker}: this run failed ({why[:300]}); it is neither resumed nor used. Change the "
                          f"recipe (see the error) and train into another output_dir, or delete {run_dir} to "
                          f"start it again")


def record_failure(run_dir: Path, info: dict, stage: str, index: int, step: int, error: str) -> None:
    """Record a failed run: FAILED (``mpo.run_folder.mark_failed``) and run.json status "failed"; no DONE."""
    where = {"stage": stage, "stage_index": index, "step": step}
    mark_failed(run_dir, error, **where)
    write_json_atomic(run_dir / "run.json", run_info(command="train", **{**info, "status": "failed",
                                                                         "failure": {"reason": error, **where}}))
    log.error("run failed: %s (recorded in %s)", error, run_dir / FAILED)


def _save_weights(trainer, final: Path, main: bool):
    tmp = temporary_dir(final, clear=main)
    trainer.accelerator.wait_for_everyone()
    trainer.save_model(str(tmp))  # gathers sharded weights (FSDP/ZeRO-3); writes on the main process
    trainer.accelerator.wait_for_everyone()
    if main:
        (tmp / "training_args.bin").unlink(missing_ok=True)  # a pickle; the arguments are in resolved_recipe.yaml
        replace_dir(tmp, final)


def _load_stage_result(model, sdir: Path, r: LLMRecipe):
    """The model as a finished stage left it."""
    if r.peft is None:
        return hf.load_causal_lm(str(sdir / "model"), f"{sdir}: model", REMOTE_FIX, dtype=hf.torch_dtype(r.model.dtype))
    from accelerate.utils import is_peft_model
    from peft import PeftModel, set_peft_model_state_dict
    from peft.utils import load_peft_weights

    if is_peft_model(model):
        set_peft_model_state_dict(model, load_peft_weights(str(sdir / "adapter")), adapter_name="default")
        return model
    return PeftModel.from_pretrained(model, str(sdir / "adapter"), is_trainable=True)


def load_trained(run_dir, device: str | None = None):
    """(model, tokenizer) of a finished run: the base model with RUN_DIR/adapter (or RUN_DIR/model)."""
    import torch

    run_dir = Path(run_dir)
    if not is_done(run_dir):
        raise ConfigError(f"{run_dir}: not a finished run (no DONE marker)")
    info = json.loads((run_dir / "run.json").read_text())
    tok = hf.load_tokenizer(str(run_dir / "tokenizer"), f"{run_dir}: tokenizer", REMOTE_FIX)
    m = info["model"]
    dtype = hf.torch_dtype(m["dtype"])
    if (run_dir / "adapter").is_dir():
        from peft import PeftModel

        base = hf.load_causal_lm(m["name_or_path"], f"{run_dir}: model", REMOTE_FIX, revision=m["revision"],
                                 trust_remote_code=m["trust_remote_code"], dtype=dtype)
        model = PeftModel.from_pretrained(base, str(run_dir / "adapter"))
    else:
        model = hf.load_causal_lm(str(run_dir / "model"), f"{run_dir}: model", REMOTE_FIX, dtype=dtype)
    model.eval()
    if device:
        model.to(torch.device(device))
    return model, tok
