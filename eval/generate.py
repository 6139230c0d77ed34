"""Outputs of a base model (plus an optional LoRA adapter) for an instruction set, in AlpacaEval's format.

    spec = spec_from_run("runs/dpo-gemma")           # or ModelSource("google/gemma-7b", adapter="...")
    info = generate_outputs(spec, instructions, "runs/dpo-gemma/eval", GenerationSettings(max_new_tokens=512))

Each instruction becomes one user message rendered with the model's chat template
(``apply_chat_template(..., add_generation_prompt=True)``), tokenised without adding special tokens
again (the template carries them). Batches are formed over prompts sorted by length (longest first, so
an out-of-memory shows at once) and left-padded. Generation uses a ``GenerationConfig`` built here
from the settings alone and installed as the model's ``generation_config`` (transformers would
otherwise fill its unset fields from the model's ``generation_config.json``: sampling, temperature,
repetition penalty, ...), so nothing changes the outputs unrecorded; the full config is written to
``generation.json``.

Resumable: every finished batch is appended to ``model_outputs.partial.jsonl`` (its first line holds
a fingerprint of model, adapter, tokenizer, chat template, instructions and settings). A rerun with the
same fingerprint skips the finished batches; with sampling, batch ``b`` is seeded with ``seed + b``, so
an interrupted and resumed run gives the same outputs as an uninterrupted one. The final
``model_outputs.json`` is written atomically, after ``generation.json``; then the partial file goes.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from mpo.errors import ConfigError, FileFormatError, InputError
from mpo.provenance import run_info
from mpo.run_folder import is_done, read_failed, write_json_atomic

from llm import hf, shipped
from llm.checks import check_adapter_folder, check_model_source, check_tokenizer_source
from mpo.inputs import check_range

from .records import json_safe, sha256_file, sha256_text, write_records_json

log = logging.getLogger("eval.generate")

OUTPUTS_FILE = "model_outputs.json"
PARTIAL_FILE = "model_outputs.partial.jsonl"
META_FILE = "generation.json"
DTYPES = hf.DTYPES
REMOTE_FIX = "pass --trust-remote-code"


@dataclass
class ModelSource:
    """What to load: base model, optional PEFT adapter, tokenizer and chat template."""

    name_or_path: str
    revision: str | None = None
    trust_remote_code: bool = False
    dtype: str = "auto"
    adapter: str | None = None
    tokenizer: str | None = None            # default: name_or_path
    tokenizer_revision: str | None = None
    chat_template: str | None = None        # overrides the tokenizer's own template
    run_dir: str | None = None


@dataclass
class GenerationSettings:
    max_new_tokens: int = 2048
    do_sample: bool = False                 # greedy by default: reproducible
    temperature: float = 0.7                # used only with do_sample
    top_p: float = 1.0                      # used only with do_sample
    top_k: int = 0                          # 0 = off; used only with do_sample
    seed: int = 0
    batch_size: int = 8
    system_prompt: str | None = None
    merge_adapter: bool = True              # merge LoRA into the weights before generating (faster)

    def check(self) -> None:
        """Every setting in its range, whether or not it is used (a wrong value is a wrong command)."""
        for key, option in (("max_new_tokens", "--max-new-tokens"), ("batch_size", "--batch-size")):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{option} must be an integer >= 1, got {v!r}")
        for key, option in (("top_k", "--top-k"), ("seed", "--seed")):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"{option} must be an integer >= 0, got {v!r}")
        if self.seed >= 2**32:
            raise ConfigError(f"--seed must be below 2**32, got {self.seed}")
        check_range(self.temperature, "--temperature", low=0, low_open=True, allow_none=False)
        check_range(self.top_p, "--top-p", low=0, high=1, low_open=True, allow_none=False)


# -- the training-run folder contract ---------------------------------------------------------------


def _get(doc: dict, path: str, source: Path, types, required: bool = True):
    node = doc
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            if required:
                raise FileFormatError(f"{source}: missing key {path!r}; a training run's run.json has "
                                      f"model.name_or_path, model.revision, model.trust_remote_code, model.dtype, "
                                      f"tokenizer.name_or_path and tokenizer.chat_template")
            return None
        node = node[part]
    if node is not None and not isinstance(node, types):
        raise FileFormatError(f"{source}: {path} should be {getattr(types, '__name__', types)}, got {node!r:.80}")
    return node


def read_run_json(run_dir) -> dict:
    path = Path(run_dir) / "run.json"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{run_dir}: not a training run folder (no run.json); pass --model NAME_OR_PATH "
                         f"[--adapter PATH] instead, or the folder `mpo train` wrote") from None
    except json.JSONDecodeError as e:
        raise FileFormatError(f"{path}: not valid JSON: {e}") from None
    if not isinstance(doc, dict):
        raise FileFormatError(f"{path}: expected a JSON object")
    return doc


def spec_from_run(run_dir, trust_remote_code: bool = False, dtype: str | None = None,
                  chat_template: str | None = None) -> ModelSource:
    """The ModelSource of a training run's folder (run.json, adapter/ or model/, optional tokenizer/).

    The layout is the one ``mpo train`` writes (llm/runner.py): run.json with the model and tokenizer
    records, ``status`` and ``weights`` ("adapter" or "model"), the final LoRA adapter in adapter/ (full
    fine-tuning: the weights in model/), the tokenizer with its chat template in tokenizer/, DONE last.
    """
    run_dir = Path(run_dir)
    doc = read_run_json(run_dir)
    src = run_dir / "run.json"
    name = _get(doc, "model.name_or_path", src, str)
    revision = _get(doc, "model.revision", src, str, required=False)
    wants_remote = bool(_get(doc, "model.trust_remote_code", src, bool, required=False))
    if wants_remote and not trust_remote_code:
        raise ConfigError(f"{src}: model.trust_remote_code is true: running code from the model repository needs "
                          f"your consent on this command too; pass --trust-remote-code")
    run_dtype = _get(doc, "model.dtype", src, str, required=False) or "auto"
    tok_name = _get(doc, "tokenizer.name_or_path", src, str, required=False) or name
    tok_template = _get(doc, "tokenizer.chat_template", src, str, required=False)
    status = doc.get("status")
    if status == "failed" or read_failed(run_dir) is not None:
        why = (doc.get("failure") or {}).get("reason", "see its FAILED file")
        raise InputError(f"{src}: the training run failed ({str(why)[:200]}); there are no trained weights to "
                         f"evaluate. Fix the recipe and train again into another output_dir")
    if status is not None and status != "done" and not is_done(run_dir):
        raise ConfigError(f"{src}: the training run is unfinished (status {status!r}, no DONE marker); finish it "
                          f"with `mpo train RECIPE` (it resumes), or evaluate a stage's adapter with --model "
                          f"{name} --adapter {run_dir}/stages/<stage>/adapter")
    if _get(doc, "model.load_in_4bit", src, bool, required=False):
        log.warning("%s: trained on a 4-bit base; generating with the base in %s (4-bit loading is not done here)",
                    src, dtype or run_dtype)
    saved_tok = run_dir / "tokenizer"
    adapter = run_dir / "adapter"
    if doc.get("weights") == "model" or (not adapter.exists() and (run_dir / "model" / "config.json").is_file()):
        if not (run_dir / "model" / "config.json").is_file():
            raise FileFormatError(f"{run_dir / 'model'}: run.json says the run saved full weights there, but there "
                                  f"is no config.json")
        name, revision, adapter = str(run_dir / "model"), None, None   # full fine-tuning: the weights themselves
    elif not (adapter / "adapter_config.json").is_file():
        raise FileFormatError(f"{adapter}: no adapter_config.json; a training run folder holds its LoRA adapter "
                              f"saved with save_pretrained in adapter/ (or pass --model and --adapter)")
    else:
        check_adapter_folder(adapter, f"{run_dir}: adapter")
    return ModelSource(
        name_or_path=name, revision=revision, trust_remote_code=trust_remote_code, dtype=dtype or run_dtype,
        adapter=str(adapter) if adapter is not None else None,
        tokenizer=str(saved_tok) if saved_tok.is_dir() else tok_name,
        tokenizer_revision=None if saved_tok.is_dir() or tok_name != name else revision,
        chat_template=chat_template if chat_template is not None else tok_template, run_dir=str(run_dir))


# -- loading -------------------------------------------------------------------------------------------


def resolve_device(device: str) -> str:
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"--device {device}: no CUDA device is visible here; use --device cpu or auto")
    return device


def load_tokenizer(spec: ModelSource):
    src = spec.tokenizer or spec.name_or_path
    what = "--tokenizer" if spec.tokenizer and not spec.run_dir else "the tokenizer"
    check_tokenizer_source(src, what)
    tok = hf.load_tokenizer(src, what, REMOTE_FIX, revision=spec.tokenizer_revision,
                            trust_remote_code=spec.trust_remote_code)
    if spec.chat_template is not None:
        tok.chat_template = spec.chat_template
    if not tok.chat_template:
        raise ConfigError(f"the tokenizer {src!r} has no chat template; pass --chat-template FILE (a Jinja "
                          f"template), or use the tokenizer the model was trained with (the run's tokenizer/)")
    tok.padding_side = "left"
    if tok.pad_token_id is None:
        if tok.eos_token_id is None:
            raise ConfigError(f"the tokenizer {src!r} has neither a pad nor an eos token; batched generation needs one")
        tok.pad_token = tok.eos_token
    return tok


def load_model(spec: ModelSource, device: str, merge_adapter: bool = True):
    what = "--model" if not spec.run_dir else f"{spec.run_dir}: model"
    check_model_source(spec.name_or_path, what, spec.trust_remote_code, remote_fix=REMOTE_FIX)
    if spec.adapter:
        check_adapter_folder(spec.adapter, "--adapter" if not spec.run_dir else f"{spec.run_dir}: adapter")
    model = hf.load_causal_lm(spec.name_or_path, what, REMOTE_FIX, revision=spec.revision,
                              trust_remote_code=spec.trust_remote_code, dtype=hf.torch_dtype(spec.dtype))
    if spec.adapter:
        from peft import PeftModel

        adapter = Path(spec.adapter)
        cfg_path = adapter / "adapter_config.json"
        if not cfg_path.is_file():
            raise FileFormatError(f"{adapter}: no adapter_config.json; pass a folder written by PEFT's save_pretrained")
        base = json.loads(cfg_path.read_text()).get("base_model_name_or_path")
        if base and base not in (spec.name_or_path, shipped.resolve(spec.name_or_path)):
            log.warning("%s was trained on %r; loading it on %r", cfg_path, base, spec.name_or_path)
        model = PeftModel.from_pretrained(model, str(adapter), is_trainable=False)
        if merge_adapter:
            model = model.merge_and_unload()
    model.to(device)
    model.eval()
    return model


def render_prompts(tokenizer, instructions: Sequence[str], system_prompt: str | None = None) -> list[str]:
    out = []
    for text in instructions:
        messages = ([{"role": "system", "content": system_prompt}] if system_prompt else []) + \
                   [{"role": "user", "content": text}]
        try:
            out.append(tokenizer.apply_chat_template(messages, add_generation_prompt=True, tokenize=False))
        except Exception as e:  # jinja2 TemplateError and friends: e.g. "System role not supported" (gemma)
            raise ConfigError(f"the chat template cannot render an instruction{' with --system-prompt' if system_prompt else ''}: "
                              f"{type(e).__name__}: {e}; drop --system-prompt or pass --chat-template FILE") from None
    return out


def generation_config(settings: GenerationSettings, tokenizer, model=None):
    """A GenerationConfig from the settings alone (the model's own defaults are not inherited)."""
    from transformers import GenerationConfig

    eos = set()
    for src in (tokenizer.eos_token_id, getattr(getattr(model, "generation_config", None), "eos_token_id", None)):
        if isinstance(src, int):
            eos.add(src)
        elif isinstance(src, (list, tuple)):
            eos.update(int(x) for x in src)
    kw = dict(max_new_tokens=settings.max_new_tokens, do_sample=settings.do_sample, num_beams=1,
              repetition_penalty=1.0, pad_token_id=tokenizer.pad_token_id, eos_token_id=sorted(eos) or None)
    if settings.do_sample:
        kw.update(temperature=settings.temperature, top_p=settings.top_p, top_k=settings.top_k)
    return GenerationConfig(**kw)


# -- generation ----------------------------------------------------------------------------------------


def _spec_record(spec: ModelSource) -> dict:
    rec = dataclasses.asdict(spec)
    rec["chat_template"] = None  # recorded as text + hash separately
    prov = shipped.provenance(spec.name_or_path)
    if prov:  # a model a package ships: its file's SHA-256 (llm.shipped); other records stay as they were
        rec["shipped"] = prov
    if spec.adapter:
        w = Path(spec.adapter) / "adapter_model.safetensors"
        rec["adapter_sha256"] = sha256_file(w) if w.is_file() else None
        cfg = Path(spec.adapter) / "adapter_config.json"
        rec["adapter_config"] = json.loads(cfg.read_text()) if cfg.is_file() else None
    return rec


def _read_partial(path: Path, fingerprint: str, n: int, restart: bool) -> dict[int, str]:
    if not path.exists():
        return {}
    lines = path.read_text(encoding="utf-8").splitlines()
    try:
        head = json.loads(lines[0]) if lines else {}
    except json.JSONDecodeError:
        head = {}
    if head.get("fingerprint") != fingerprint:
        if restart:
            path.unlink()
            return {}
        raise ConfigError(f"{path}: an interrupted generation with different settings (model, adapter, tokenizer, "
                          f"chat template, instructions or generation settings) is in this folder; pass --restart "
                          f"to discard it, or choose another --out")
    done = {}
    for line in lines[1:]:
        try:
            rec = json.loads(line)
            done[int(rec["i"])] = str(rec["output"])
        except (json.JSONDecodeError, KeyError, ValueError, TypeError):
            continue  # a torn last line from an interruption: that batch is regenerated
    return {i: o for i, o in done.items() if 0 <= i < n}


def generate_outputs(spec: ModelSource, instructions: Sequence[dict], out_dir, settings: GenerationSettings,
                     name: str, dataset: str = "custom", instructions_info: dict | None = None,
                     device: str = "auto", overwrite: bool = False, restart: bool = False,
                     on_batch: Callable[[int, int], None] | None = None) -> dict:
    """Generate (or finish generating) ``out_dir/model_outputs.json``; returns what ``generation.json`` holds."""
    import torch
    from tqdm.auto import tqdm

    settings.check()
    check_model_source(spec.name_or_path, "--model" if not spec.run_dir else f"{spec.run_dir}: model",
                       spec.trust_remote_code, remote_fix="pass --trust-remote-code")
    if spec.adapter:  # before anything is written: a pickled or missing adapter is refused here
        check_adapter_folder(spec.adapter, "--adapter" if not spec.run_dir else f"{spec.run_dir}: adapter")
    check_tokenizer_source(spec.tokenizer or spec.name_or_path, "--tokenizer" if spec.tokenizer and not spec.run_dir
                           else "the tokenizer")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final, partial, meta_path = out_dir / OUTPUTS_FILE, out_dir / PARTIAL_FILE, out_dir / META_FILE
    texts = [r["instruction"] for r in instructions]
    n = len(texts)

    tokenizer = load_tokenizer(spec)
    prompts = render_prompts(tokenizer, texts, settings.system_prompt)
    template = tokenizer.chat_template if isinstance(tokenizer.chat_template, str) else json.dumps(tokenizer.chat_template)
    spec_rec = _spec_record(spec)
    key = {"model": spec_rec, "settings": dataclasses.asdict(settings), "name": name, "dataset": dataset,
           "instructions_sha256": sha256_text(json.dumps(texts)), "chat_template_sha256": sha256_text(template)}
    fingerprint = sha256_text(json.dumps(json_safe(key), sort_keys=True))

    if final.exists() and not overwrite:
        try:
            old = json.loads(meta_path.read_text())
        except (OSError, json.JSONDecodeError):
            old = {}
        if old.get("fingerprint") == fingerprint and old.get("complete"):
            log.info("%s is complete for these settings; nothing to do (--overwrite regenerates)", final)
            partial.unlink(missing_ok=True)
            return old
        raise ConfigError(f"{final} exists and was made with other settings (or its {META_FILE} is missing); pass "
                          f"--overwrite to replace it, or choose another --out")
    if overwrite:
        partial.unlink(missing_ok=True)
    done = _read_partial(partial, fingerprint, n, restart)
    resumed = len(done)
    if resumed:
        log.info("resuming %s: %d of %d outputs already generated", partial, resumed, n)

    device = resolve_device(device)
    ids = [tokenizer(p, add_special_tokens=False)["input_ids"] for p in prompts]
    order = sorted(range(n), key=lambda i: -len(ids[i]))
    batches = [order[k:k + settings.batch_size] for k in range(0, n, settings.batch_size)]
    todo = [(b, idx) for b, idx in enumerate(batches) if not all(i in done for i in idx)]

    gen_cfg = None
    t0 = time.time()
    new_tokens = 0
    if todo:
        model = load_model(spec, device, settings.merge_adapter)
        gen_cfg = generation_config(settings, tokenizer, model)
        # transformers fills unset fields of a passed config from model.generation_config (the model's own
        # generation_config.json: sampling, temperature, penalties...); replacing it keeps only ours
        model.generation_config = gen_cfg
        if not partial.exists():
            partial.write_text(json.dumps({"fingerprint": fingerprint, "n": n}) + "\n", encoding="utf-8")
        bar = tqdm(total=n, initial=len(done), unit="instr", desc="generate", dynamic_ncols=True)
        with open(partial, "a", encoding="utf-8") as f:
            for b, idx in todo:
                batch = tokenizer.pad({"input_ids": [ids[i] for i in idx]}, return_tensors="pt")
                batch = {k: v.to(device) for k, v in batch.items()}
                if settings.do_sample:
                    torch.manual_seed(settings.seed + b)
                with torch.no_grad():
                    out = model.generate(**batch, generation_config=gen_cfg)
                gen = out[:, batch["input_ids"].shape[1]:]
                lines = []
                before = {i for i in idx if i in done}
                for row, i in zip(gen, idx):
                    done[i] = tokenizer.decode(row, skip_special_tokens=True).strip()
                    new_tokens += int((row != tokenizer.pad_token_id).sum())
                    lines.append(json.dumps({"i": i, "output": done[i]}, ensure_ascii=False))
                f.write("\n".join(lines) + "\n")
                f.flush()
                os.fsync(f.fileno())
                bar.update(len(idx) - sum(1 for i in idx if i in before))
                bar.set_postfix(tok_s=f"{new_tokens / max(time.time() - t0, 1e-9):.0f}")
                if on_batch is not None:
                    on_batch(b, len(done))
        bar.close()
    elapsed = time.time() - t0

    records = [{"instruction": texts[i], "output": done[i], "generator": name,
                "dataset": instructions[i].get("dataset", dataset)} for i in range(n)]
    meta = run_info(
        command="eval generate", complete=True, fingerprint=fingerprint, output=str(final), n=n,
        generator=name, model=spec_rec, chat_template=template, chat_template_sha256=key["chat_template_sha256"],
        settings=dataclasses.asdict(settings),
        generation_config=(gen_cfg if gen_cfg is not None else generation_config(settings, tokenizer)).to_dict(),
        device=device, instructions=instructions_info or {}, instructions_sha256=key["instructions_sha256"],
        resumed_with=resumed, generated_now=n - resumed, seconds=round(elapsed, 2), new_tokens=new_tokens,
        example_prompt=prompts[0] if prompts else None)
    write_json_atomic(meta_path, json_safe(meta))
    write_records_json(final, records)
    partial.unlink(missing_ok=True)
    log.info("wrote %s (%d outputs, %d generated now in %.1f s)", final, n, n - resumed, elapsed)
    return meta
