"""``MPOTrainer``: TRL's ``DPOTrainer`` with its loss taken from an ``mpo`` objective.

Everything else is TRL's: dataset preparation (plain and conversational data, chat templates),
the collator (chosen and rejected concatenated on dim 0), the fused LM head that gives per-token
log-probabilities without materialising logits, PEFT handling, distributed training, logging.
TRL 1.x has no loss hook, so ``compute_loss`` is overridden (FACTS.md, "TRL 1.x"):

* the policy forward gives the summed log-likelihoods of chosen and rejected completions and their
  lengths (completion tokens);
* the reference forward runs only when ``objective.needs_reference``; a reference-free objective
  never runs one (and no reference model is created for it). With PEFT the reference is the same
  weights with the adapters disabled (or, when training continues an adapter, TRL's frozen "ref"
  copy of it);
* ``progress = state.global_step / state.max_steps`` is passed for temporally-aware objectives;
* the loss is ``objective.terms(batch)["loss"].mean()``;
* on CPU the fused head scores only the completion positions, as TRL does on Triton devices
  (``compact_scoring``): the same losses, gradients within float32 rounding, 0.6-0.7x the step time on
  SmolLM2-135M;
* with ``shared_prompt=True`` each pair is one row, its prompt computed once for both answers
  (``llm.shared_prompt``): the same log-likelihoods on about 0.6-0.75 of the positions;
* an objective that never reads the rejected side (``chosen_only``: SFT, and so every ``kind: sft``
  stage) forwards the chosen rows alone;
* with ``lora_sum_fp32=True`` the LoRA layers add their correction in fp32 under bf16 autocast
  (``llm.lora_precision``), which plain autocast partly rounds away.

Logged metrics: TRL's (rewards/chosen, rewards/rejected, rewards/accuracies, rewards/margins,
logps/chosen, logps/rejected, logits/chosen, logits/rejected, entropy, mean_token_accuracy,
num_tokens; the rejected side's left out for a ``chosen_only`` objective, SFT, which never runs it)
plus ``objective/<term>`` for each part the objective returns (TA-MPO: alpha, sft, po) and
``objective/progress``. Rewards are TRL's implicit rewards: ``beta * (log pi - log pi_ref)``
for objectives with a reference, ``beta * log pi`` without one (length-averaged where the objective
length-normalises, as TRL's CPO/SimPO trainer logs), with the objective's ``beta`` (``args.beta``
when it has none).
"""

from __future__ import annotations

import contextlib
import logging
import math
from pathlib import Path
from typing import Any
from unittest import mock

import torch
from accelerate.utils import is_peft_model
from trl import DPOConfig, DPOTrainer
from trl.trainer import dpo_trainer as _dpo_module
from trl.trainer import utils as _trl_utils

import mpo
from llm import shared_prompt as _shared
from llm.lora_precision import keep_lora_sums_fp32
from mpo.errors import ConfigError, NonFiniteError

log = logging.getLogger("llm")

NON_FINITE_FIX = ("Lower the stage's learning_rate (or the objective's beta), keep training.max_grad_norm > 0, or "
                  "train in fp32/bf16 rather than fp16")

_NON_MODEL_KEYS = {"completion_mask", "ref_chosen_logps", "ref_rejected_logps"}
_PACKABLE_KEYS = {"input_ids", "attention_mask"} | _NON_MODEL_KEYS  # a batch with more (images) keeps TRL's layout


@contextlib.contextmanager
def compact_scoring():
    """TRL's fused LM head projects only the positions that have a label on Triton devices, and every
    position elsewhere (so that compiled backends such as Neuron keep one tile shape). In eager CPU mode
    the compact path gives the same log-likelihoods (the gradients differ by float32 rounding, the
    projection's row blocks being other ones) and skips the prompt and padding positions: about half of
    them on the verifiable-instruction bench, 0.6-0.7x the time of a forward and backward
    (``benchmarks/policy_forward.py``). Inside this context CPU tensors take it too; other devices keep
    TRL's choice."""
    choose = getattr(_trl_utils, "_use_triton", None)
    if choose is None:  # a TRL without this switch: its own choice stands (tests check that it is there)
        yield
        return
    with mock.patch.object(_trl_utils, "_use_triton", lambda device: device.type == "cpu" or choose(device)):
        yield


@contextlib.contextmanager
def _lora_sums_fp32(model, handles: list):
    """``lora_sum_fp32`` (``llm.lora_precision``): a PEFT model's LoRA layers hooked now; one that TRL wraps
    inside DPOTrainer's init, hooked as it is wrapped, before TRL may precompute reference log-likelihoods.
    The hooks' handles are appended to ``handles``."""
    if is_peft_model(model):
        handles += keep_lora_sums_fp32(model)
    original = _dpo_module.get_peft_model

    def wrap_and_hook(*a, **kw):
        wrapped = original(*a, **kw)
        handles.extend(keep_lora_sums_fp32(wrapped))
        return wrapped

    with mock.patch.object(_dpo_module, "get_peft_model", wrap_and_hook):
        yield


def as_objective(objective: Any) -> mpo.Objective:
    """An ``mpo.Objective`` from an objective, a name, an ``{name, params}`` dict or an objective file."""
    if isinstance(objective, mpo.Objective):
        return objective
    if isinstance(objective, dict):
        return mpo.objective_from_dict(objective)
    if isinstance(objective, (str, Path)):
        if str(objective).endswith(".json") or Path(objective).is_file():
            return mpo.load_objective(objective)
        return mpo.objective(str(objective))
    raise ConfigError(f"objective: expected an mpo.Objective, a name, a dict or an objective file, got {objective!r}")


def _per_token(out, place):
    """The fused head's per-token outputs that MPOTrainer reads, each put in place by ``place``."""
    return _trl_utils.FusedCausalLMOutput(**{k: place(getattr(out, k)) for k in ("log_probs", "entropy", "mean_logits",
                                                                                  "is_top1")})


class MPOTrainer(DPOTrainer):
    """Preference optimisation with any ``mpo`` objective (Mirror Preference Optimization).

    Takes DPOTrainer's arguments plus ``objective`` (an ``mpo.Objective``, a name such as ``"ta_mpo"``,
    a ``{"name", "params"}`` dict or an objective file path) and ``shared_prompt`` (the policy forward
    computes each pair's prompt once: ``llm.shared_prompt``; needs sdpa or eager attention). The
    ``DPOConfig`` loss options (``loss_type``, ``ld_alpha``, ``f_divergence_type``, ``use_weighting``)
    must stay at their defaults: the objective is the loss.
    """

    _tag_names = ["trl", "mirror-preference-optimization"]
    _name = "Mirror Preference Optimization"
    _paper = {}

    def __init__(self, model, ref_model=None, args: DPOConfig | None = None, data_collator=None, train_dataset=None,
                 eval_dataset=None, processing_class=None, compute_metrics=None, callbacks=None,
                 optimizers=(None, None), quantization_config=None, peft_config=None, *, objective,
                 shared_prompt: bool = False, lora_sum_fp32: bool = False):
        self.objective = as_objective(objective)
        self.shared_prompt = bool(shared_prompt)
        self.shared_prompt_batches = [0, 0]  # packed, kept in TRL's layout (a pair without a shared prompt)
        loaded_by_trl = isinstance(model, str)
        if self.shared_prompt and not loaded_by_trl:  # before TRL's init, which may precompute
            self._check_shared_prompt(model)
        if args is not None:
            bad = []
            if list(args.loss_type) != ["sigmoid"] or args.loss_weights not in (None, [1.0]):
                bad.append("loss_type/loss_weights")
            if args.ld_alpha is not None:
                bad.append("ld_alpha")
            if args.f_divergence_type != "reverse_kl":
                bad.append("f_divergence_type")
            if args.use_weighting:
                bad.append("use_weighting")
            if bad:
                raise ConfigError(f"MPOTrainer takes its loss from the objective; leave {', '.join(bad)} at the "
                                  "DPOConfig defaults (choose the loss with objective=...)")
            if args.precompute_ref_log_probs and not self.objective.needs_reference:
                log.info("objective %r needs no reference: precompute_ref_log_probs is ignored", self.objective.name)
                args.precompute_ref_log_probs = False
        beta = self.objective.beta
        self.reward_beta = beta if beta is not None else float(args.beta if args is not None else 0.1)

        patch = contextlib.nullcontext()
        if not self.objective.needs_reference and ref_model is None and peft_config is None and not is_peft_model(model):
            # Full fine-tuning with a reference-free objective: DPOTrainer would load a second copy of
            # the weights as the reference. Nothing uses it, so its loader returns None for it (the
            # policy, when given by name, is loaded before Trainer.__init__ runs and is not affected).
            original = _dpo_module.create_model_from_path

            def create_policy_only(*a, **kw):
                if getattr(self, "accelerator", None) is not None:  # past Trainer.__init__: the reference
                    return None
                return original(*a, **kw)

            patch = mock.patch.object(_dpo_module, "create_model_from_path", create_policy_only)
        # the hooks stay on the model until remove_lora_sum_hooks: a next stage that does not ask for them
        self.lora_sum_hooks: list = []
        lora_sums = _lora_sums_fp32(model, self.lora_sum_hooks) if lora_sum_fp32 else contextlib.nullcontext()
        with patch, lora_sums:
            super().__init__(model, ref_model=ref_model, args=args, data_collator=data_collator,
                             train_dataset=train_dataset, eval_dataset=eval_dataset, processing_class=processing_class,
                             compute_metrics=compute_metrics, callbacks=callbacks, optimizers=optimizers,
                             quantization_config=quantization_config, peft_config=peft_config)

        if is_peft_model(self.model) and "ref" in self.model.peft_config and not self.objective.needs_reference:
            # TRL copied the starting adapter as the reference; a reference-free objective never reads it.
            self.model.delete_adapter("ref")
        if self.shared_prompt and loaded_by_trl:  # a model given by name is only loaded now
            self._check_shared_prompt(self.model)
        self.reference_forward_passes = 0  # counted, so tests and benchmarks can see what ran
        self._step_loss = 0.0  # this optimizer step's loss, summed over its micro-batches
        self._totals_of = None  # the TrainerState the stage totals were last read from

    def remove_lora_sum_hooks(self) -> None:
        """Undo ``lora_sum_fp32`` on the model (a stage passes its model on to the next, which decides anew)."""
        for handle in self.lora_sum_hooks:
            handle.remove()
        self.lora_sum_hooks.clear()

    @staticmethod
    def _check_shared_prompt(model):
        config = model.config
        attention = getattr(config, "_attn_implementation", None)
        if attention not in _shared.ATTENTION_WITH_MASKS:
            raise ConfigError(f"training.shared_prompt needs an attention that takes a 4-D mask "
                              f"({' or '.join(_shared.ATTENTION_WITH_MASKS)}); the model uses {attention!r}: set "
                              "model.attn_implementation: sdpa, or shared_prompt: false")
        text = config.get_text_config()
        if hasattr(text, "output_router_logits") and getattr(text, "router_aux_loss_coef", 0.0):  # TRL's aux_loss_enabled
            raise ConfigError("training.shared_prompt: the MoE load-balancing loss reads a 2-D attention mask; "
                              "set shared_prompt: false for this model")

    # ------------------------------------------------------------------------------------------------
    # Whole-stage totals. They live in ``state.stateful_callbacks[STAGE_TOTALS]``, so every checkpoint's
    # trainer_state.json holds them as of its step and a resumed stage continues them: its final
    # train_loss, reference pass count and num_tokens are those of the whole stage, as if uninterrupted.
    STAGE_TOTALS = "MPOStageTotals"

    def stage_totals(self) -> dict:
        """{"loss_sum", "steps", "reference_forward_passes", "num_tokens"} of the stage so far (resumes included)."""
        store = self.state.stateful_callbacks
        entry = store.get(self.STAGE_TOTALS)
        if not isinstance(entry, dict) or "attributes" not in entry:
            entry = store[self.STAGE_TOTALS] = {"args": {}, "attributes": {
                "loss_sum": 0.0, "steps": 0, "reference_forward_passes": 0, "num_tokens": 0}}
        totals = entry["attributes"]
        if self._totals_of is not self.state:  # a new or resumed state: continue its token count
            self._totals_of = self.state
            self._total_train_tokens = int(totals.get("num_tokens", 0))
        return totals

    def stage_train_loss(self) -> float | None:
        """The mean optimizer-step loss of the whole stage (what an uninterrupted run reports)."""
        t = self.stage_totals()
        return t["loss_sum"] / t["steps"] if t["steps"] else None

    def _where(self) -> str:
        return f"stage {self.args.run_name or '?'}, step {self.state.global_step + 1} of {self.state.max_steps}"

    def training_step(self, model, inputs, num_items_in_batch=None):
        loss = super().training_step(model, inputs, num_items_in_batch)
        self._step_loss = self._step_loss + loss.detach().float()
        return loss

    def _get_grad_norm(self, model, grad_norm=None):
        # Called once per optimizer step, on every process, before optimizer.step(): a non-finite
        # gradient norm stops the run here, before it reaches the weights.
        grad_norm = super()._get_grad_norm(model, grad_norm=grad_norm)
        if grad_norm is not None:
            g = float(grad_norm.item() if hasattr(grad_norm, "item") else grad_norm)
            if not math.isfinite(g):
                raise NonFiniteError(f"{self._where()}: the gradient norm is not finite ({g}); the weights were not "
                                     f"updated with it. {NON_FINITE_FIX}")
        step_loss = self._step_loss
        if isinstance(step_loss, torch.Tensor) and self.accelerator.num_processes > 1:
            step_loss = self.accelerator.reduce(step_loss.reshape(1), reduction="mean")
        totals = self.stage_totals()
        totals["loss_sum"] += float(step_loss.item() if isinstance(step_loss, torch.Tensor) else step_loss)
        totals["steps"] += 1
        totals["num_tokens"] = int(self._total_train_tokens)
        self._step_loss = 0.0
        return grad_norm

    def log(self, logs, *args, **kwargs):
        if "train_loss" in logs and "train_runtime" in logs:  # the stage's closing line: report the whole stage
            loss = self.stage_train_loss()
            if loss is not None:
                logs = {**logs, "train_loss": loss}
        return super().log(logs, *args, **kwargs)

    # ------------------------------------------------------------------------------------------------
    def progress(self) -> float:
        """Training progress t = global_step / max_steps in [0, 1] (0 before training starts)."""
        max_steps = getattr(self.state, "max_steps", 0) or 0
        return min(self.state.global_step / max_steps, 1.0) if max_steps > 0 else 0.0

    def reference_logps(self, inputs):
        """Summed reference log-likelihoods of chosen and rejected: from the batch when precomputed (by
        TRL's ``precompute_ref_log_probs``, or given as dataset columns: ``llm.reference``), else one
        no-grad forward of the reference (adapters disabled with PEFT)."""
        if self.precompute_ref_logps or "ref_chosen_logps" in inputs:
            return inputs["ref_chosen_logps"], inputs["ref_rejected_logps"]
        self.reference_forward_passes += 1
        self.stage_totals()["reference_forward_passes"] += 1
        return self.compute_ref_log_probs(self.ref_model if self.ref_model is not None else self.model, inputs)

    def compute_ref_log_probs(self, model, inputs):
        # Also reached from TRL's precompute_ref_log_probs, inside DPOTrainer.__init__. TRL's code (the
        # reference adapter, no grad) around the policy's own forward: its layout, its compact scoring.
        def forward(**_):
            return self.policy_forward(model, inputs)

        return super().compute_ref_log_probs(forward, inputs)

    def compute_loss(self, model, inputs, return_outputs=False, num_items_in_batch=None):
        mode = "train" if self.model.training else "eval"
        obj = self.objective
        if mode == "train":
            self.stage_totals()  # after a resume: continue the stage's token count before logging it
        gather = self.accelerator.gather_for_metrics

        outputs = self.policy_forward(model, inputs)
        shift_mask = inputs["completion_mask"][..., 1:]
        seq_len = shift_mask.size(1)
        per_token_logps = outputs.log_probs[:, -seq_len:]
        logps = (per_token_logps * shift_mask).sum(dim=1)
        lengths = shift_mask.sum(dim=1).to(logps.dtype)
        chosen_logps, rejected_logps = logps.chunk(2, dim=0)
        len_chosen, len_rejected = lengths.chunk(2, dim=0)

        ref_chosen = ref_rejected = None
        if obj.needs_reference:
            ref_chosen, ref_rejected = self.reference_logps(inputs)
            ref_chosen, ref_rejected = ref_chosen.to(logps.device), ref_rejected.to(logps.device)

        progress = self.progress()
        batch = mpo.PairBatch(chosen_logps, rejected_logps, ref_chosen, ref_rejected, len_chosen, len_rejected,
                              progress)
        terms = obj.terms(batch)
        loss = terms["loss"].mean()
        if mode == "train":
            # NaN/inf losses would be dropped from the logs by transformers (shown as 0.0) and trained on:
            # stop at the first one, on every process together.
            finite = torch.isfinite(loss.detach()).reshape(1).float()
            if self.accelerator.num_processes > 1:
                finite = self.accelerator.reduce(finite, reduction="min")
            if not bool(finite.item()):
                raise NonFiniteError(f"{self._where()}: the loss is not finite ({loss.item()}; objective "
                                     f"{obj.name}). {NON_FINITE_FIX}")

        if self.aux_loss_enabled:
            aux_loss = outputs.aux_loss
            loss = loss + self.router_aux_loss_coef * aux_loss
            self._metrics[mode]["aux_loss"].append(gather(aux_loss).mean().item())

        self._log_metrics(mode, inputs, outputs, shift_mask, seq_len, chosen_logps, rejected_logps, ref_chosen,
                          ref_rejected, len_chosen, len_rejected, terms, progress)

        if return_outputs:
            # As DPOTrainer: the fused head builds no logits, so compute_metrics gets them from a second pass.
            with torch.no_grad():
                outputs = model(**self._model_kwargs(inputs))
            return loss, outputs
        return loss

    def _model_kwargs(self, inputs) -> dict:
        kwargs = {k: v for k, v in inputs.items() if k not in _NON_MODEL_KEYS}
        kwargs["use_cache"] = False
        if self.aux_loss_enabled:
            kwargs["output_router_logits"] = True
        return kwargs

    def policy_forward(self, model, inputs):
        """The policy's per-token outputs (``log_probs``, ``entropy``, ``mean_logits``, ``is_top1``) in
        TRL's layout ``(2B, L - 1)``: TRL's padded rows, or with ``shared_prompt`` one packed row per pair
        (``llm.shared_prompt``), unpacked; a batch that cannot be packed keeps TRL's layout. An objective
        that never reads the rejected side (``chosen_only``: SFT) runs the chosen rows alone."""
        plain = set(inputs) <= _PACKABLE_KEYS
        if self.objective.chosen_only and plain:
            return self._chosen_forward(model, inputs)
        packed = self._pack(inputs) if self.shared_prompt and plain else None
        if packed is None:
            return self._padded_forward(model, inputs)
        with compact_scoring():
            out = model(input_ids=packed.input_ids, position_ids=packed.position_ids,
                        attention_mask=packed.attention_mask, shift_labels=packed.shift_labels,
                        fused_lm_head=True, use_cache=False)
        return _per_token(out, lambda x: _shared.unpack(packed, x))

    def _padded_forward(self, model, inputs):
        """TRL's padded rows through the fused head (compact scoring)."""
        labels = inputs["input_ids"].masked_fill(inputs["completion_mask"] == 0, -100)
        with compact_scoring():
            return model(**self._model_kwargs(inputs), labels=labels, fused_lm_head=True)

    def _pack(self, inputs):
        packed = _shared.pack(inputs["input_ids"], inputs["attention_mask"], inputs["completion_mask"],
                              getattr(self.processing_class, "pad_token_id", None) or 0)
        self.shared_prompt_batches[packed is None] += 1
        if packed is None and self.shared_prompt_batches[1] == 1:
            log.warning("shared_prompt: a batch whose chosen and rejected rows do not share a right-padded "
                        "prompt is trained in TRL's layout (counted in trainer.shared_prompt_batches)")
        return packed

    def _chosen_forward(self, model, inputs):
        """The chosen rows alone, trimmed to their longest; the rejected rows' outputs are zero. The loss
        of a ``chosen_only`` objective is the same, at the cost of half the rows."""
        rows, width = inputs["input_ids"].shape
        half = rows // 2
        used = min(max(int(inputs["attention_mask"][:half].sum(dim=1).max()), 2), width)  # right-padded: the rest is padding
        chosen = {k: inputs[k][:half, :used] for k in ("input_ids", "attention_mask", "completion_mask")}
        out = self._padded_forward(model, chosen)

        def in_trl_rows(x):
            full = x.new_zeros((rows, width - 1) + tuple(x.shape[2:]))
            full[:half, :used - 1] = x[:, -(used - 1):]  # prompt-learning PEFT prepends virtual tokens
            return full

        return _per_token(out, in_trl_rows)

    # ------------------------------------------------------------------------------------------------
    @torch.no_grad()
    def _log_metrics(self, mode, inputs, outputs, shift_mask, seq_len, chosen_logps, rejected_logps, ref_chosen,
                     ref_rejected, len_chosen, len_rejected, terms, progress):
        m = self._metrics[mode]
        gather = self.accelerator.gather_for_metrics
        mask = shift_mask
        chosen_mask, rejected_mask = mask.chunk(2, dim=0)
        both = not self.objective.chosen_only  # a chosen-only objective never scored the rejected side
        if not both:
            mask = torch.cat([chosen_mask, torch.zeros_like(rejected_mask)])

        entropy_sum = gather((outputs.entropy[:, -seq_len:] * mask).sum()).sum()
        total = gather(mask.sum()).sum()
        m["entropy"].append((entropy_sum / total).item() if total > 0 else 0.0)
        if mode == "train":
            self._total_train_tokens += gather(inputs["attention_mask"].sum()).sum().item() // self._tp_size
        m["num_tokens"] = [self._total_train_tokens]

        chosen_logits, rejected_logits = outputs.mean_logits[:, -seq_len:].chunk(2, dim=0)
        for name, lg, mk in (("chosen", chosen_logits, chosen_mask), ("rejected", rejected_logits, rejected_mask))[:1 + both]:
            s, n = gather(lg[mk.bool()].sum()).sum().item(), gather(mk.sum()).sum().item()
            m[f"logits/{name}"].append(s / n if n > 0 else 0.0)
        chosen_top1, _ = outputs.is_top1[:, -seq_len:].chunk(2, dim=0)
        correct = gather((chosen_top1 & chosen_mask.bool()).sum()).sum()
        n = gather(chosen_mask.sum()).sum()
        m["mean_token_accuracy"].append((correct / n).item() if n > 0 else 0.0)

        # Implicit rewards, as TRL defines them for DPO (with a reference) and CPO/SimPO/ORPO (without).
        rc, rr = chosen_logps.detach(), rejected_logps.detach()
        if ref_chosen is not None:
            rc, rr = rc - ref_chosen, rr - ref_rejected
        if self.objective.length_normalizes:
            rc, rr = rc / len_chosen.clamp(min=1), rr / len_rejected.clamp(min=1)
        chosen_rewards, rejected_rewards = self.reward_beta * rc, self.reward_beta * rr
        m["rewards/chosen"].append(gather(chosen_rewards).mean().item())
        m["logps/chosen"].append(gather(chosen_logps.detach()).mean().item())
        if both:
            m["rewards/rejected"].append(gather(rejected_rewards).mean().item())
            m["rewards/accuracies"].append(gather((chosen_rewards > rejected_rewards).float()).mean().item())
            m["rewards/margins"].append(gather(chosen_rewards - rejected_rewards).mean().item())
            m["logps/rejected"].append(gather(rejected_logps.detach()).mean().item())

        for key, value in terms.items():
            if key != "loss" and isinstance(value, torch.Tensor):
                m[f"objective/{key}"].append(gather(value.detach().float()).mean().item())
        m["objective/progress"].append(float(progress))
