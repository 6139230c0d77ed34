"""LLM recipes: the schema, ``base:`` inheritance and the cross-field checks, all without torch.

A recipe is YAML with ``kind: llm``. ``recipe_from_dict(data, source)`` (what ``mpo validate`` and
``mpo train`` call) returns a validated :class:`LLMRecipe` or raises :class:`mpo.errors.ConfigError`
naming the file, the key path, what was expected and the nearest valid key. Every key is documented
in docs/llm.md.

Loading (read, ``base:`` inheritance, overrides, then this module's validation) is ``mpo.recipe.load``,
the same for every kind. The resolved recipe a run writes has no ``base:``.

Importing this module imports numpy, PyYAML and ``mpo`` only: validating a recipe is fast and never
loads torch, transformers or TRL.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping, NamedTuple

import mpo
from mpo.errors import ConfigError, check_positive, nearest
from mpo.recipe import (SAFE_NAME, ObjectiveSpec, build, check_folder_name, default_name, fail, find_path, load,
                        objective_from_spec, to_dict)

# Chat templates by name, for base models whose tokenizer has none. Written for this project.
CHAT_TEMPLATES = {
    # The zephyr layout the alignment-handbook uses for base models, with the BOS token first
    # (gemma needs it; apply_chat_template adds no special tokens of its own).
    "zephyr": (
        "{{ bos_token }}{% for message in messages %}"
        "{{ '<|' + message['role'] + '|>\n' + message['content'] + eos_token + '\n' }}"
        "{% endfor %}{% if add_generation_prompt %}{{ '<|assistant|>\n' }}{% endif %}"
    ),
    "chatml": (
        "{% for message in messages %}"
        "{{ '<|im_start|>' + message['role'] + '\n' + message['content'] + '<|im_end|>' + '\n' }}"
        "{% endfor %}{% if add_generation_prompt %}{{ '<|im_start|>assistant\n' }}{% endif %}"
    ),
}

LOCAL_DATA_SUFFIXES = (".json", ".jsonl", ".parquet", ".csv", ".arrow")


# ---------------------------------------------------------------------------------------------------
# The schema
# ---------------------------------------------------------------------------------------------------


@dataclass
class ModelSpec:
    name_or_path: str
    revision: str | None = None
    trust_remote_code: bool = False
    dtype: Literal["auto", "bfloat16", "float16", "float32"] = "bfloat16"
    attn_implementation: str | None = None
    load_in_4bit: bool = False
    adapter: str | None = None
    is_sft_checkpoint: bool = False


@dataclass
class TokenizerSpec:
    name_or_path: str | None = None
    revision: str | None = None
    chat_template: str | None = None
    pad_token: str | None = None


@dataclass
class PeftSpec:
    r: int = 128
    lora_alpha: float = 256
    lora_dropout: float = 0.05
    target_modules: str | list[str] = "all-linear"
    bias: Literal["none", "all", "lora_only"] = "none"
    use_rslora: bool = False

    def __post_init__(self):
        check_positive(self, integers=("r",))
        if not 0.0 <= self.lora_dropout < 1.0:
            raise ConfigError(f"lora_dropout: expected a number in [0, 1), got {self.lora_dropout}")


@dataclass
class ColumnsSpec:
    prompt: str | None = "prompt"
    chosen: str = "chosen"
    rejected: str = "rejected"


@dataclass
class DatasetSpec:
    name: str
    split: str = "train"
    config: str | None = None
    revision: str | None = None
    fraction: float = 1.0
    columns: ColumnsSpec = field(default_factory=ColumnsSpec)

    def __post_init__(self):
        if not 0.0 < self.fraction <= 1.0:
            raise ConfigError(f"fraction: expected a number in (0, 1], got {self.fraction}")


@dataclass
class DataSpec:
    train: list[DatasetSpec]
    eval: list[DatasetSpec] = field(default_factory=list)
    shuffle: bool = True
    num_proc: int | None = None

    def __post_init__(self):
        if not self.train:
            raise ConfigError("train: expected at least one dataset")


# Attentions that take an arbitrary 4-D mask, which ``training.shared_prompt`` builds (llm.shared_prompt);
# Flash Attention takes none.
ATTENTION_WITH_MASKS = ("sdpa", "eager")


@dataclass
class TrainingSpec:
    per_device_train_batch_size: int = 2
    per_device_eval_batch_size: int = 2
    gradient_accumulation_steps: int = 32
    max_length: int | None = 2048
    gradient_checkpointing: bool = True
    precision: Literal["bf16", "fp16", "fp32"] = "bf16"
    lora_sum_fp32: bool = False  # LoRA's correction added in fp32 under bf16/fp16 autocast (llm/lora_precision.py)
    optim: str = "adamw_torch"
    lr_scheduler_type: str = "cosine"
    warmup_ratio: float = 0.1
    weight_decay: float = 0.0
    max_grad_norm: float = 1.0
    logging_steps: int = 10
    save_steps: int = 100
    save_total_limit: int | None = 2
    eval_steps: int | None = None
    precompute_ref_log_probs: bool = False
    shared_prompt: bool = False
    dataloader_num_workers: int = 0
    report_to: list[str] = field(default_factory=list)
    use_cpu: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        check_positive(self, integers=("per_device_train_batch_size", "per_device_eval_batch_size",
                                       "gradient_accumulation_steps", "logging_steps", "save_steps"))
        if self.max_length is not None and self.max_length < 2:
            raise ConfigError(f"max_length: expected an integer >= 2 or null, got {self.max_length}")
        if not 0.0 <= self.warmup_ratio < 1.0:
            raise ConfigError(f"warmup_ratio: expected a number in [0, 1), got {self.warmup_ratio}")


@dataclass
class StageSpec:
    name: str
    kind: Literal["sft", "po"] = "po"
    objective: ObjectiveSpec | None = None
    epochs: float = 1.0
    max_steps: int = -1
    learning_rate: float = 5e-5
    training: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not SAFE_NAME.fullmatch(self.name) or ".." in self.name:
            raise ConfigError(f"name: expected letters, digits, '_', '.' or '-' (it names a folder), got {self.name!r}")
        if not self.learning_rate > 0:
            raise ConfigError(f"learning_rate: expected a number > 0, got {self.learning_rate}")
        if self.max_steps <= 0 and not self.epochs > 0:
            raise ConfigError(f"epochs: expected a number > 0 (or max_steps > 0), got {self.epochs}")


class PlannedStage(NamedTuple):
    objective: "mpo.Objective"
    training: TrainingSpec


@dataclass(kw_only=True)
class LLMRecipe:
    kind: Literal["llm"]
    name: str | None = None
    description: str | None = None
    model: ModelSpec
    tokenizer: TokenizerSpec = field(default_factory=TokenizerSpec)
    peft: PeftSpec | None = field(default_factory=PeftSpec)
    data: DataSpec
    objective: ObjectiveSpec | None = None
    stages: list[StageSpec]
    training: TrainingSpec = field(default_factory=TrainingSpec)
    output_dir: str | None = None
    seed: int = 42

    # -- the plan (not recipe keys) ----------------------------------------------------------------
    def plan(self, source: str = "<recipe>") -> tuple["PlannedStage", ...]:
        """Every stage's objective and training arguments, built on the first call (validation's) and
        kept on the recipe, so the checks, the runner and the benches read the same objects."""
        if "_plan" not in self.__dict__:
            self.__dict__["_plan"] = tuple(PlannedStage(_stage_objective(self, i, source), _stage_training(self, i, source))
                                           for i in range(len(self.stages)))
        return self.__dict__["_plan"]

    def stage_objective(self, i: int) -> "mpo.Objective":
        """The ``mpo`` objective stage ``i`` trains with."""
        return self.plan()[i].objective

    def stage_training(self, i: int) -> TrainingSpec:
        """The training arguments of stage ``i``: ``training`` with the stage's ``training`` on top."""
        return self.plan()[i].training

    def stage_dir_name(self, i: int) -> str:
        return f"{i}-{self.stages[i].name}"


def load_recipe(path, overrides: list[str] = ()) -> LLMRecipe:
    """Read ``path``, merge its bases, apply ``key.sub=value`` overrides, validate (``mpo.recipe.load``)."""
    return load(path, overrides, kind="llm")


# ---------------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------------


def _stage_objective(r: LLMRecipe, i: int, source: str) -> "mpo.Objective":
    st = r.stages[i]
    if st.objective is not None:
        return objective_from_spec(st.objective, source, f"stages.{i}.objective")
    if st.kind == "sft":
        # Supervised fine-tuning on the chosen completions, mean token log-likelihood (as TRL's
        # SFTTrainer and the alignment-handbook SFT the thesis ran).
        return mpo.objective("sft", length_normalize=True)
    if r.objective is None:
        raise fail(source, f"stages.{i}.objective",
                    "a 'po' stage needs an objective: set objective: {name: ..., params: {...}} at the top of the "
                    "recipe or in the stage")
    return objective_from_spec(r.objective, source, "objective")


def _stage_training(r: LLMRecipe, i: int, source: str) -> TrainingSpec:
    merged = {**to_dict(r.training), **r.stages[i].training}
    t = build(TrainingSpec, merged, source, f"stages.{i}.training")
    attention = r.model.attn_implementation
    if t.shared_prompt and attention not in (None, *ATTENTION_WITH_MASKS):  # None: transformers' default, sdpa
        raise fail(source, "training.shared_prompt",
                   f"needs an attention that takes a 4-D mask (sdpa or eager), but model.attn_implementation is "
                   f"{attention!r}: set shared_prompt: false or attn_implementation: sdpa")
    return t


def is_two_step(obj: "mpo.Objective") -> bool:
    """Trained after an SFT stage (``Objective.two_step``: every objective with a reference, whose
    reference should be the SFT model, and SimPO, as in the thesis's sections 4.2 and 5)."""
    return obj.two_step


def _check_chat_template(t: str | None, source: str):
    if t is None or t in CHAT_TEMPLATES or t == "model" or "{%" in t or "{{" in t:
        return
    if t.endswith(".jinja") or "/" in t:
        if find_path(t, source) is None:
            raise fail(source, "tokenizer.chat_template", f"no such template file {t!r}")
        return
    raise fail(source, "tokenizer.chat_template",
                f"expected a template name ({', '.join(CHAT_TEMPLATES)}, or 'model' for the tokenizer's own), a "
                f"Jinja template or a .jinja file, got {t!r}.{nearest(t, [*CHAT_TEMPLATES, 'model'])}")


def _check_dataset(d: DatasetSpec, source: str, where: str):
    if d.name.endswith(LOCAL_DATA_SUFFIXES) and find_path(d.name, source) is None:
        raise fail(source, f"{where}.name", f"no such data file {d.name!r} (a name ending in "
                                            f"{'/'.join(LOCAL_DATA_SUFFIXES)} is read as a local file)")


def _absolutise_paths(r: LLMRecipe, source: str):
    """Local paths found relative to the current or the recipe's folder become absolute, so the
    resolved recipe a run writes means the same thing from anywhere."""
    def fix(p):
        found = find_path(p, source) if p is not None else None
        return str(found) if found is not None else p

    for spec in [r.objective] + [s.objective for s in r.stages]:
        if spec is not None and spec.file is not None:
            spec.file = fix(spec.file)
    r.model.adapter = fix(r.model.adapter)
    t = r.tokenizer.chat_template
    if t is not None and t not in CHAT_TEMPLATES and t != "model" and "{" not in t:
        r.tokenizer.chat_template = fix(t)
    for d in r.data.train + r.data.eval:
        d.name = fix(d.name)  # a local file or folder if one exists there, else a Hub dataset id


def recipe_from_dict(data: Mapping, source: str = "recipe") -> LLMRecipe:
    """The validated recipe, or a ConfigError naming file, key path, what was expected, nearest key.
    ``data`` is the recipe after ``base:`` merging and overrides (``mpo.recipe.load``)."""
    r = build(LLMRecipe, data, source)
    if r.name is not None:
        check_folder_name(r.name, source, "name")

    if not r.stages:
        raise fail(source, "stages", "expected at least one stage, e.g. [{name: po, kind: po, epochs: 1}]")
    names = [s.name for s in r.stages]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise fail(source, f"stages.{i}.name", f"stage name {n!r} is used twice; stage names must differ")

    if r.model.load_in_4bit and r.peft is None:
        raise fail(source, "model.load_in_4bit", "4-bit weights cannot be trained directly: set peft (LoRA, "
                                                  "i.e. QLoRA) or load_in_4bit: false")
    if r.model.adapter is not None and r.peft is None:
        raise fail(source, "model.adapter", "an adapter to start from needs peft settings (peft: {...})")
    if r.model.adapter is not None and find_path(r.model.adapter, source) is None:
        raise fail(source, "model.adapter", f"no such adapter folder {r.model.adapter!r}")
    _check_chat_template(r.tokenizer.chat_template, source)
    for i, d in enumerate(r.data.train):
        _check_dataset(d, source, f"data.train.{i}")
    for i, d in enumerate(r.data.eval):
        _check_dataset(d, source, f"data.eval.{i}")
    if r.objective is not None:
        objective_from_spec(r.objective, source, "objective")

    _absolutise_paths(r, source)

    sft_before = r.model.is_sft_checkpoint
    for i, (st, (obj, _)) in enumerate(zip(r.stages, r.plan(source))):
        where = f"stages.{i}.objective" if st.objective is not None else "objective"
        if st.kind == "sft" and obj.needs_reference:
            raise fail(source, where, f"an 'sft' stage trains without a reference, but objective {obj.name!r} "
                                       "needs one; use kind: po")
        if st.kind == "po" and is_two_step(obj) and not sft_before:
            why = ("its reference should be the supervised fine-tuned model" if obj.needs_reference
                   else "it has no SFT term and no reference, so it is trained after SFT")
            raise fail(source, f"stages.{i}",
                        f"objective {obj.name!r} is two-step ({why}), but no SFT stage comes before stage "
                        f"{st.name!r}. Add a stage {{name: sft, kind: sft, epochs: 3}} before it, or set "
                        "model.is_sft_checkpoint: true if model.name_or_path is already supervised fine-tuned")
        if st.kind == "sft":
            sft_before = True
    return r


def resolved(r: LLMRecipe, source: str | None = None) -> LLMRecipe:
    """A copy with the defaults a run fills in: output_dir, name (from the file name), which must be a
    plain name (it names the run's folder)."""
    from mpo.inputs import path_name

    name = default_name(r.name, source, "run")
    path_name(name, "name", "it names the run (and its default output_dir runs/llm/<name>); set name: to a "
                            "plain name, or output_dir: to the folder you want")
    out = r.output_dir or f"runs/llm/{name}"
    plan = r.plan(source or "<recipe>")
    r = dataclasses.replace(r, name=name, output_dir=out)
    r.__dict__["_plan"] = plan  # name and output_dir change no stage
    return r
