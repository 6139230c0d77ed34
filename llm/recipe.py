"""LLM recipes: the schema, ``base:`` inheritance and the cross-field checks, all without torch.

A recipe is YAML with ``kind: llm``. ``recipe_from_dict(data, source)`` (what ``mpo validate`` and
``mpo train`` call) returns a validated :class:`LLMRecipe` or raises :class:`mpo.errors.ConfigError`
naming the file, the key path, what was expected and the nearest valid key. Every key is documented
in docs/llm.md.

``base:`` names one recipe file or a list of them (paths relative to the recipe's folder) whose keys
are merged under this file's: mappings merge key by key, everything else (lists included) is
replaced. Bases may have bases of their own. The resolved recipe a run writes has no ``base:``.

Importing this module imports numpy, PyYAML and ``mpo`` only: validating a recipe is fast and never
loads torch, transformers or TRL.
"""

from __future__ import annotations

import copy
import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping

import mpo
from mpo.errors import ConfigError, MPOError, nearest
from mpo.recipe import apply_overrides, build, read_yaml, to_dict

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


def _fail(source: str, where: str, message: str) -> ConfigError:
    return ConfigError(f"{source}: {where}: {message}")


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
        if self.r < 1:
            raise ConfigError(f"r: expected a positive integer, got {self.r}")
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


@dataclass
class ObjectiveSpec:
    name: str | None = None
    file: str | None = None
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if (self.name is None) == (self.file is None):
            raise ConfigError("expected exactly one of 'name' (an objective, see `mpo objectives`) or 'file' "
                              "(an objective file saved by the bench)")


@dataclass
class TrainingSpec:
    per_device_train_batch_size: int = 2
    per_device_eval_batch_size: int = 2
    gradient_accumulation_steps: int = 32
    max_length: int | None = 2048
    gradient_checkpointing: bool = True
    precision: Literal["bf16", "fp16", "fp32"] = "bf16"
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
    dataloader_num_workers: int = 0
    report_to: list[str] = field(default_factory=list)
    use_cpu: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        for key in ("per_device_train_batch_size", "per_device_eval_batch_size", "gradient_accumulation_steps",
                    "logging_steps", "save_steps"):
            if getattr(self, key) < 1:
                raise ConfigError(f"{key}: expected a positive integer, got {getattr(self, key)}")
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
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", self.name):
            raise ConfigError(f"name: expected letters, digits, '_', '.' or '-' (it names a folder), got {self.name!r}")
        if not self.learning_rate > 0:
            raise ConfigError(f"learning_rate: expected a number > 0, got {self.learning_rate}")
        if self.max_steps <= 0 and not self.epochs > 0:
            raise ConfigError(f"epochs: expected a number > 0 (or max_steps > 0), got {self.epochs}")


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

    # -- resolved views (not recipe keys) -----------------------------------------------------------
    def stage_objective(self, i: int) -> "mpo.Objective":
        """The ``mpo`` objective stage ``i`` trains with."""
        return _stage_objective(self, i, "<recipe>")

    def stage_training(self, i: int) -> TrainingSpec:
        """The training arguments of stage ``i``: ``training`` with the stage's ``training`` on top."""
        return _stage_training(self, i, "<recipe>")

    def stage_dir_name(self, i: int) -> str:
        return f"{i}-{self.stages[i].name}"


# ---------------------------------------------------------------------------------------------------
# base: inheritance
# ---------------------------------------------------------------------------------------------------


def _names_other(base: Mapping, top: Mapping) -> bool:
    keys = [k for k in ("name", "file") if k in top]
    return bool(keys) and any(top.get(k) != base.get(k) for k in ("name", "file"))


def _deep_merge(base: Any, top: Any, root: bool = False) -> Any:
    """``top`` over ``base``: mappings merge key by key, except that a mapping naming something else
    (another ``name`` or ``file``: a different objective, stage or dataset) replaces the base's; a
    mapping of list indices (what a ``stages.1.epochs=2`` override leaves on a file whose stages come
    from its base) patches a list; anything else replaces."""
    if isinstance(base, Mapping) and isinstance(top, Mapping) and (root or not _names_other(base, top)):
        out = dict(base)
        for k, v in top.items():
            out[k] = _deep_merge(base[k], v) if k in base else copy.deepcopy(v)
        return out
    if isinstance(base, list) and isinstance(top, Mapping) and top and all(str(k).isdigit() for k in top):
        out = copy.deepcopy(base)
        for k, v in top.items():
            i = int(k)
            if i >= len(out):
                raise ConfigError(f"list index {i} is out of range (the list has {len(out)} items)")
            out[i] = _deep_merge(out[i], v)
        return out
    return copy.deepcopy(top)


def resolve_bases(data: Mapping, source: str, _seen: tuple = ()) -> dict:
    """``data`` with its ``base:`` files merged underneath (recursively), ``base`` removed."""
    data = dict(data)
    bases = data.pop("base", None)
    if bases is None:
        return data
    if isinstance(bases, str):
        bases = [bases]
    if not isinstance(bases, list) or not all(isinstance(b, str) for b in bases):
        raise _fail(source, "base", f"expected a recipe path or a list of them, got {bases!r}")
    folder = Path(source).parent if Path(source).suffix in (".yaml", ".yml") else Path.cwd()
    merged: dict = {}
    for b in bases:
        path = (folder / b).resolve()
        if not path.is_file():
            raise _fail(source, "base", f"no such recipe file {b!r} (looked for {path})")
        if str(path) in _seen or str(path) == str(Path(source).resolve()):
            raise _fail(source, "base", f"{b!r} includes itself (a cycle of base: files)")
        parent = resolve_bases(read_yaml(path), str(path), _seen + (str(Path(source).resolve()),))
        merged = _deep_merge(merged, parent, root=True)
    try:
        return _deep_merge(merged, data, root=True)
    except ConfigError as e:
        raise _fail(source, "base", f"cannot apply this file's keys over its base: {e}") from None


def load_recipe(path, overrides: list[str] = ()) -> LLMRecipe:
    """Read ``path``, merge its bases, apply ``key.sub=value`` overrides, validate."""
    path = Path(path)
    data = resolve_bases(read_yaml(path), str(path))
    data = apply_overrides(data, list(overrides), source=f"{path} (overrides)")
    return recipe_from_dict(data, str(path))


# ---------------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------------


def _find_path(p: str, source: str) -> Path | None:
    """A relative path is tried against the current folder, then the recipe's folder."""
    cand = Path(p).expanduser()
    if cand.is_absolute():
        return cand if cand.exists() else None
    for base in (Path.cwd(), Path(source).parent):
        if (base / cand).exists():
            return (base / cand).resolve()
    return None


def _objective_from_spec(spec: ObjectiveSpec, source: str, where: str) -> "mpo.Objective":
    if spec.file is not None:
        found = _find_path(spec.file, source)
        if found is None or not found.is_file():
            raise _fail(source, f"{where}.file", f"no such objective file {spec.file!r} (looked in the current "
                                                 f"folder and in {Path(source).parent})")
        try:
            obj = mpo.load_objective(found)
            return obj.replace(**spec.params) if spec.params else obj
        except MPOError as e:
            raise _fail(source, f"{where}.file" if not spec.params else f"{where}.params", str(e)) from None
    try:
        return mpo.Objective(spec.name, dict(spec.params))
    except ConfigError as e:
        msg = str(e)
        sub = "name" if msg.startswith("unknown objective") else "params"
        raise _fail(source, f"{where}.{sub}", msg) from None


def _stage_objective(r: LLMRecipe, i: int, source: str) -> "mpo.Objective":
    st = r.stages[i]
    if st.objective is not None:
        return _objective_from_spec(st.objective, source, f"stages.{i}.objective")
    if st.kind == "sft":
        # Supervised fine-tuning on the chosen completions, mean token log-likelihood (as TRL's
        # SFTTrainer and the alignment-handbook SFT the thesis ran).
        return mpo.objective("sft", length_normalize=True)
    if r.objective is None:
        raise _fail(source, f"stages.{i}.objective",
                    "a 'po' stage needs an objective: set objective: {name: ..., params: {...}} at the top of the "
                    "recipe or in the stage")
    return _objective_from_spec(r.objective, source, "objective")


def _stage_training(r: LLMRecipe, i: int, source: str) -> TrainingSpec:
    merged = {**to_dict(r.training), **r.stages[i].training}
    return build(TrainingSpec, merged, source, f"stages.{i}.training")


def is_two_step(obj: "mpo.Objective") -> bool:
    """Trained after an SFT stage (``Objective.two_step``: every objective with a reference, whose
    reference should be the SFT model, and SimPO, as in the thesis's sections 4.2 and 5)."""
    return obj.two_step


def _check_chat_template(t: str | None, source: str):
    if t is None or t in CHAT_TEMPLATES or t == "model" or "{%" in t or "{{" in t:
        return
    if t.endswith(".jinja") or "/" in t:
        if _find_path(t, source) is None:
            raise _fail(source, "tokenizer.chat_template", f"no such template file {t!r}")
        return
    raise _fail(source, "tokenizer.chat_template",
                f"expected a template name ({', '.join(CHAT_TEMPLATES)}, or 'model' for the tokenizer's own), a "
                f"Jinja template or a .jinja file, got {t!r}.{nearest(t, [*CHAT_TEMPLATES, 'model'])}")


def _check_dataset(d: DatasetSpec, source: str, where: str):
    if d.name.endswith(LOCAL_DATA_SUFFIXES) and _find_path(d.name, source) is None:
        raise _fail(source, f"{where}.name", f"no such data file {d.name!r} (a name ending in "
                                            f"{'/'.join(LOCAL_DATA_SUFFIXES)} is read as a local file)")


def _absolutise_paths(r: LLMRecipe, source: str):
    """Local paths found relative to the current or the recipe's folder become absolute, so the
    resolved recipe a run writes means the same thing from anywhere."""
    def fix(p):
        found = _find_path(p, source) if p is not None else None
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
    """The validated recipe, or a ConfigError naming file, key path, what was expected, nearest key."""
    data = resolve_bases(data, source)
    r = build(LLMRecipe, data, source)

    if not r.stages:
        raise _fail(source, "stages", "expected at least one stage, e.g. [{name: po, kind: po, epochs: 1}]")
    names = [s.name for s in r.stages]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise _fail(source, f"stages.{i}.name", f"stage name {n!r} is used twice; stage names must differ")

    if r.model.load_in_4bit and r.peft is None:
        raise _fail(source, "model.load_in_4bit", "4-bit weights cannot be trained directly: set peft (LoRA, "
                                                  "i.e. QLoRA) or load_in_4bit: false")
    if r.model.adapter is not None and r.peft is None:
        raise _fail(source, "model.adapter", "an adapter to start from needs peft settings (peft: {...})")
    if r.model.adapter is not None and _find_path(r.model.adapter, source) is None:
        raise _fail(source, "model.adapter", f"no such adapter folder {r.model.adapter!r}")
    _check_chat_template(r.tokenizer.chat_template, source)
    for i, d in enumerate(r.data.train):
        _check_dataset(d, source, f"data.train.{i}")
    for i, d in enumerate(r.data.eval):
        _check_dataset(d, source, f"data.eval.{i}")
    if r.objective is not None:
        _objective_from_spec(r.objective, source, "objective")

    _absolutise_paths(r, source)

    sft_before = r.model.is_sft_checkpoint
    for i, st in enumerate(r.stages):
        obj = _stage_objective(r, i, source)
        _stage_training(r, i, source)
        where = f"stages.{i}.objective" if st.objective is not None else "objective"
        if st.kind == "sft" and obj.needs_reference:
            raise _fail(source, where, f"an 'sft' stage trains without a reference, but objective {obj.name!r} "
                                       "needs one; use kind: po")
        if st.kind == "po" and is_two_step(obj) and not sft_before:
            why = ("its reference should be the supervised fine-tuned model" if obj.needs_reference
                   else "it has no SFT term and no reference, so it is trained after SFT")
            raise _fail(source, f"stages.{i}",
                        f"objective {obj.name!r} is two-step ({why}), but no SFT stage comes before stage "
                        f"{st.name!r}. Add a stage {{name: sft, kind: sft, epochs: 3}} before it, or set "
                        "model.is_sft_checkpoint: true if model.name_or_path is already supervised fine-tuned")
        if st.kind == "sft":
            sft_before = True
    return r


def resolved(r: LLMRecipe, source: str | None = None) -> LLMRecipe:
    """A copy with the defaults a run fills in: output_dir, name (from the file name)."""
    stem = Path(source).stem if source else "run"
    name = r.name or stem
    out = r.output_dir or f"runs/llm/{name}"
    return dataclasses.replace(r, name=name, output_dir=out)
