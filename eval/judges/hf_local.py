"""A local Hugging Face judge for AlpacaEval: one forward pass, log-probabilities of the answer tokens.

AlpacaEval's weighted judges (``weighted_alpaca_eval_gpt4_turbo`` and kin) ask the judge for a single
token naming the better output (``m`` or ``M`` in the ``alpaca_eval_clf`` prompt) and read the top
log-probabilities of that token; ``logprob_parser`` turns them into a preference
``2 - p(first better)`` so that the win rate is an expected value rather than a count. Its own
``huggingface_local_completions`` samples text (and passes ``load_in_8bit``, which transformers 5
rejects), so it cannot feed that parser. This function does: it renders each (ChatML) judge prompt with
the judge's chat template, runs the model once over the batch and returns, for the next token, the
log-probabilities of each answer token in the OpenAI ``logprobs`` layout the parser reads::

    {"logprobs": {"content": [{"token": "M", "logprob": -0.02,
                               "top_logprobs": [{"token": "m", "logprob": -3.9}, {"token": "M", "logprob": -0.02}]}]},
     "text": "M"}

Each answer token must be one token of the judge's vocabulary (checked). Log-probabilities are the full
log-softmax over the vocabulary (not renormalised over the answer tokens; the parser does that).
Prompts longer than the judge's context are not truncated: they get no log-probabilities, AlpacaEval
records no preference for them, and ``mpo eval alpaca`` reports them as failed.

Models are cached per process (AlpacaEval calls the function once per chunk of 128 pairs).
"""

from __future__ import annotations

import inspect
import logging
import time
from typing import Sequence

from mpo.errors import ConfigError

log = logging.getLogger("eval.judges.hf_local")

_LOADED: dict[tuple, tuple] = {}


def _load(model_name, revision, tokenizer_name, trust_remote_code, dtype, device, adapter):
    key = (model_name, revision, tokenizer_name, trust_remote_code, dtype, device, adapter)
    if key in _LOADED:
        return _LOADED[key]
    from ..generate import ModelSource, load_model, resolve_device
    from mpo.errors import InputError

    from transformers import AutoTokenizer

    dev = resolve_device(device)
    spec = ModelSource(name_or_path=model_name, revision=revision, trust_remote_code=trust_remote_code, dtype=dtype,
                     adapter=adapter)
    try:
        tok = AutoTokenizer.from_pretrained(tokenizer_name or model_name, revision=None if tokenizer_name else revision,
                                            trust_remote_code=trust_remote_code)
    except (OSError, ValueError) as e:
        raise InputError(f"judge tokenizer {tokenizer_name or model_name!r} could not be loaded: "
                         f"{str(e).splitlines()[0][:300]}") from None
    tok.padding_side = "left"
    if tok.pad_token_id is None:
        tok.pad_token = tok.eos_token if tok.eos_token is not None else tok.unk_token
    model = load_model(spec, dev, merge_adapter=True)
    _LOADED.clear()  # one judge in memory at a time
    _LOADED[key] = (tok, model, dev)
    return _LOADED[key]


def answer_token_ids(tokenizer, answer_tokens: Sequence[str]) -> list[int]:
    ids = []
    for t in answer_tokens:
        enc = tokenizer.encode(t, add_special_tokens=False)
        if len(enc) != 1:
            raise ConfigError(f"judge answer token {t!r} is {len(enc)} tokens for this tokenizer ({enc}); each answer "
                              f"token must be exactly one token: set completions_kwargs.answer_tokens (and the "
                              f"parser's numerator_token/denominator_tokens) to single tokens of the judge")
        if tokenizer.unk_token_id is not None and enc[0] == tokenizer.unk_token_id and t != tokenizer.unk_token:
            raise ConfigError(f"judge answer token {t!r} is not in the judge's vocabulary (it encodes to the unknown "
                              f"token); choose answer tokens the judge knows")
        ids.append(enc[0])
    if len(set(ids)) != len(ids):
        raise ConfigError(f"judge answer tokens {list(answer_tokens)} map to the same token id(s) {ids}")
    return ids


def hf_logprob_completions(
    prompts: Sequence[str],
    model_name: str,
    answer_tokens: Sequence[str] = ("m", "M"),
    revision: str | None = None,
    tokenizer_name: str | None = None,
    adapter: str | None = None,
    trust_remote_code: bool = False,
    dtype: str = "auto",
    device: str = "auto",
    batch_size: int = 4,
    is_chatml_prompt: bool = True,
    max_length: int | None = None,
) -> dict[str, list]:
    """AlpacaEval ``fn_completions``: next-token log-probabilities of ``answer_tokens`` for each prompt.

    ``is_chatml_prompt``: the prompt is ChatML (``<|im_start|>system ... <|im_end|>``, as AlpacaEval's
    templates are) and is converted to messages and rendered with the judge's chat template; otherwise
    it is fed as raw text. ``max_length``: the judge's context (default: the model's
    ``max_position_embeddings``).
    """
    import torch

    from ..alpaca import _import_alpaca_eval

    _import_alpaca_eval()  # quietly (its import warns and raises the root logger's level)
    from alpaca_eval.utils import prompt_to_chatml

    n = len(prompts)
    if n == 0:
        return dict(completions=[], completions_all=[], price_per_example=[], time_per_example=[])
    if batch_size < 1:
        raise ConfigError(f"judge completions_kwargs.batch_size must be at least 1, got {batch_size}")
    tok, model, dev = _load(model_name, revision, tokenizer_name, trust_remote_code, dtype, device, adapter)
    ids_answer = answer_token_ids(tok, answer_tokens)
    limit = max_length or getattr(model.config, "max_position_embeddings", None)

    texts = []
    for p in prompts:
        if is_chatml_prompt:
            texts.append(tok.apply_chat_template(prompt_to_chatml(p), add_generation_prompt=True, tokenize=False))
        else:
            texts.append(p)
    enc = [tok(t, add_special_tokens=not is_chatml_prompt)["input_ids"] for t in texts]

    accepts_positions = "position_ids" in inspect.signature(model.forward).parameters
    results: list[dict | None] = [None] * n
    order = sorted(range(n), key=lambda i: -len(enc[i]))
    too_long = [i for i in order if limit is not None and len(enc[i]) > limit]
    for i in too_long:
        log.warning("judge prompt %d has %d tokens, more than the judge's context %d: no preference for it",
                    i, len(enc[i]), limit)
        results[i] = {"logprobs": {"content": [{"token": "", "logprob": None, "top_logprobs": []}]},
                      "text": ""}
    order = [i for i in order if i not in set(too_long)]
    from tqdm.auto import tqdm

    t0 = time.time()
    bar = tqdm(total=len(order), unit="pair", desc=f"judge {model_name.rstrip('/').rsplit('/', 1)[-1]}",
               dynamic_ncols=True, leave=False)
    for k in range(0, len(order), batch_size):
        idx = order[k:k + batch_size]
        batch = tok.pad({"input_ids": [enc[i] for i in idx]}, return_tensors="pt")
        inputs = {"input_ids": batch["input_ids"].to(dev), "attention_mask": batch["attention_mask"].to(dev)}
        if accepts_positions:
            pos = inputs["attention_mask"].long().cumsum(-1) - 1
            inputs["position_ids"] = pos.clamp(min=0)
        with torch.no_grad():
            logits = model(**inputs).logits[:, -1, :].float()
        logp = torch.log_softmax(logits, dim=-1)[:, ids_answer].cpu().tolist()
        for row, i in zip(logp, idx):
            top = [{"token": t, "logprob": float(lp)} for t, lp in zip(answer_tokens, row)]
            best = max(top, key=lambda d: d["logprob"])
            results[i] = {"logprobs": {"content": [{"token": best["token"], "logprob": best["logprob"],
                                                    "top_logprobs": top}]},
                          "text": best["token"]}
        bar.update(len(idx))
    bar.close()
    per = (time.time() - t0) / n
    return dict(completions=[r["text"] for r in results], completions_all=results,
                price_per_example=[0.0] * n, time_per_example=[per] * n)


def accepted_kwargs() -> set[str]:
    return set(inspect.signature(hf_logprob_completions).parameters) - {"prompts"}
