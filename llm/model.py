"""Model, tokenizer and LoRA settings from a recipe (transformers and PEFT, loaded here only)."""

from __future__ import annotations

import importlib.util
import logging
from pathlib import Path

from mpo.errors import ConfigError

from mpo.inputs import read_text

from . import hf, shipped
from .recipe import CHAT_TEMPLATES, LLMRecipe, ModelSpec, PeftSpec, TokenizerSpec

log = logging.getLogger("llm")
REMOTE_FIX = "set model.trust_remote_code: true"


def resolve_chat_template(spec: TokenizerSpec, tokenizer) -> str | None:
    """The template string the tokenizer will use (None: the tokenizer has none and none was asked)."""
    t = spec.chat_template
    if t is None or t == "model":
        return tokenizer.chat_template
    if t in CHAT_TEMPLATES:
        return CHAT_TEMPLATES[t]
    if "{%" in t or "{{" in t:
        return t
    return read_text(Path(t).expanduser(), "tokenizer.chat_template")


def load_tokenizer(spec: TokenizerSpec, model: ModelSpec):
    name = spec.name_or_path or model.name_or_path
    tok = hf.load_tokenizer(name, "tokenizer.name_or_path" if spec.name_or_path else "model.name_or_path", REMOTE_FIX,
                            revision=spec.revision if spec.name_or_path else model.revision,
                            trust_remote_code=model.trust_remote_code)
    template = resolve_chat_template(spec, tok)
    if template is not None:
        tok.chat_template = template
    if spec.pad_token is not None:
        if spec.pad_token not in tok.get_vocab():
            raise ConfigError(f"tokenizer.pad_token: {spec.pad_token!r} is not in the tokenizer's vocabulary")
        tok.pad_token = spec.pad_token
    elif tok.pad_token is None:
        tok.pad_token = tok.eos_token
    return tok


def quantization_config(spec: ModelSpec):
    """QLoRA's 4-bit NF4 with double quantisation, computing in the model's dtype (bitsandbytes needed)."""
    if not spec.load_in_4bit:
        return None
    if importlib.util.find_spec("bitsandbytes") is None:
        raise ConfigError("model.load_in_4bit: needs the bitsandbytes package (pip install bitsandbytes, on a CUDA "
                          "machine), or set model.load_in_4bit: false")
    import torch
    from transformers import BitsAndBytesConfig

    compute = hf.torch_dtype(spec.dtype)
    return BitsAndBytesConfig(load_in_4bit=True, bnb_4bit_quant_type="nf4", bnb_4bit_use_double_quant=True,
                              bnb_4bit_compute_dtype=torch.bfloat16 if compute == "auto" else compute)


def load_model(spec: ModelSpec):
    """The base causal LM (not yet wrapped with PEFT)."""
    kwargs = {"revision": spec.revision, "trust_remote_code": spec.trust_remote_code, "dtype": hf.torch_dtype(spec.dtype)}
    if spec.attn_implementation:
        kwargs["attn_implementation"] = spec.attn_implementation
    q = quantization_config(spec)
    if q is not None:
        import torch
        from accelerate import PartialState

        kwargs["quantization_config"] = q
        if torch.cuda.is_available():  # 4-bit weights are placed as they load: on this process's GPU
            kwargs["device_map"] = {"": PartialState().local_process_index}
    model = hf.load_causal_lm(spec.name_or_path, "model.name_or_path", REMOTE_FIX, **kwargs)
    if q is not None:
        from peft import prepare_model_for_kbit_training

        model = prepare_model_for_kbit_training(model, use_gradient_checkpointing=False)
    return model


def lora_config(spec: PeftSpec):
    from peft import LoraConfig

    return LoraConfig(r=spec.r, lora_alpha=spec.lora_alpha, lora_dropout=spec.lora_dropout,
                      target_modules=spec.target_modules, bias=spec.bias, use_rslora=spec.use_rslora,
                      task_type="CAUSAL_LM")


def model_record(r: LLMRecipe, tokenizer_template: str | None) -> dict:
    """The ``model`` and ``tokenizer`` entries of run.json (the contract ``mpo eval generate`` reads);
    a model a package ships adds ``shipped``: the package, the file and its SHA-256."""
    prov = shipped.provenance(r.model.name_or_path)
    return {
        "model": {"name_or_path": r.model.name_or_path, "revision": r.model.revision,
                  "trust_remote_code": r.model.trust_remote_code, "dtype": r.model.dtype,
                  "load_in_4bit": r.model.load_in_4bit, **({"shipped": prov} if prov else {})},
        "tokenizer": {"name_or_path": r.tokenizer.name_or_path or r.model.name_or_path,
                      "chat_template": tokenizer_template},
    }
