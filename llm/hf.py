"""The one Hugging Face loading layer: every causal LM and tokenizer the project loads (``mpo train``'s,
``mpo eval generate``'s, the benches') goes through here, with one mapping of transformers' load errors
to the project's (exit 2, naming the key or option and the fix) and one dtype table. A model a package
ships (``llm.shipped``) resolves to its converted folder first; after loading, every source is the same."""

from __future__ import annotations

from mpo.errors import ConfigError, InputError

from . import shipped

DTYPES = ("auto", "bfloat16", "float16", "float32")
DTYPE_ALIASES = {"bf16": "bfloat16", "fp16": "float16", "half": "float16", "fp32": "float32", "float": "float32"}


def torch_dtype(name: str):
    """"auto" or the torch dtype a name (or a common alias: bf16, fp16, fp32) stands for."""
    import torch

    name = DTYPE_ALIASES.get(name, name)
    if name not in DTYPES:
        raise ConfigError(f"dtype {name!r} is not one of {', '.join(DTYPES)}")
    return "auto" if name == "auto" else getattr(torch, name)


def load_error(e: Exception, what: str, name: str, remote_fix: str) -> Exception:
    """A loading failure of transformers as a project error: remote code (a ConfigError with
    ``remote_fix``, e.g. "set model.trust_remote_code: true" or "pass --trust-remote-code"), or anything
    else (an InputError with transformers' first line)."""
    msg = str(e).strip().splitlines()[0][:300] if str(e).strip() else type(e).__name__
    if "trust_remote_code" in str(e) or "custom code" in str(e):
        return ConfigError(f"{what}: {name} needs code from the model repository; read that code first, then "
                           f"{remote_fix} if you trust it, or use a model transformers supports natively")
    return InputError(f"{what}: could not load {name!r}: {msg} (a Hub id needs the network or the HF cache; a "
                      f"local folder must hold what save_pretrained writes)")


def load_causal_lm(name_or_path: str, what: str, remote_fix: str, **kwargs):
    """``AutoModelForCausalLM.from_pretrained`` of a Hub id, a local folder or a shipped model."""
    from transformers import AutoModelForCausalLM

    try:
        return AutoModelForCausalLM.from_pretrained(shipped.resolve(name_or_path), **kwargs)
    except (OSError, ValueError, KeyError) as e:
        raise load_error(e, what, name_or_path, remote_fix) from None


def load_tokenizer(name_or_path: str, what: str, remote_fix: str, **kwargs):
    """``AutoTokenizer.from_pretrained`` of a Hub id, a local folder or a shipped model."""
    from transformers import AutoTokenizer

    try:
        return AutoTokenizer.from_pretrained(shipped.resolve(name_or_path), **kwargs)
    except (OSError, ValueError, KeyError) as e:
        raise load_error(e, what, name_or_path, remote_fix) from None
