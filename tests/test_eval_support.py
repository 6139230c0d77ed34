"""Shared pieces of the eval tests (no tests here): offline guard, tiny models and runs, scripted judges.

Everything is built in the test: a tiny word-level tokenizer with a chat template and random 2-layer
Llamas (tests/tiny_lm.py) saved to temporary folders, a training-run folder in the trainer's layout
(run.json, adapter/ with a non-zero LoRA, tokenizer/, resolved_recipe.yaml), judge configs. Nothing is
downloaded: ``offline`` sets HF_HUB_OFFLINE=1 (and the in-process flag huggingface_hub read at import),
points the HF cache at an empty folder and makes every internet socket connect fail.
"""

from __future__ import annotations

import json
import math
import re
import socket
from pathlib import Path

import pytest

from tiny_lm import FILLER, instructions as tiny_instructions  # noqa: F401  (FILLER used by the tests)

TINY_TEMPLATE = "<|im_start|>system\nyou are a judge .\n<|im_end|>\n<|im_start|>user\n{instruction} . one : {output_1} . " \
                "two : {output_2} . which is good ?\n<|im_end|>"
SCRIPT_TEMPLATE = "<|im_start|>user\nInstruction: {instruction}\n<<A>>{output_1}<</A>>\n<<B>>{output_2}<</B>>\n<|im_end|>"


class NetworkBlocked(RuntimeError):
    pass


@pytest.fixture
def offline(monkeypatch, tmp_path):
    """No Hub, no internet: HF offline flags, an empty HF cache, and socket connects that raise."""
    for k in ("HF_HUB_OFFLINE", "HF_DATASETS_OFFLINE", "TRANSFORMERS_OFFLINE"):
        monkeypatch.setenv(k, "1")
    cache = tmp_path / "hf_cache"
    cache.mkdir()
    monkeypatch.setenv("HF_HOME", str(cache))
    monkeypatch.setenv("HF_HUB_CACHE", str(cache / "hub"))
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    try:
        import huggingface_hub.constants as hc

        monkeypatch.setattr(hc, "HF_HUB_OFFLINE", True)
        monkeypatch.setattr(hc, "HF_HUB_CACHE", str(cache / "hub"))
    except ImportError:
        pass
    attempts = []

    def refuse(self, address, *a, **k):
        if self.family in (socket.AF_INET, socket.AF_INET6):
            attempts.append(address)
            raise NetworkBlocked(f"network blocked in tests: connect to {address}")
        return real_connect(self, address, *a, **k)

    real_connect = socket.socket.connect
    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket.socket, "connect_ex", refuse)
    def refuse_create(address, *a, **k):
        attempts.append(address)
        raise NetworkBlocked(f"network blocked in tests: connect to {address}")

    monkeypatch.setattr(socket, "create_connection", refuse_create)
    yield attempts


# -- tiny models and runs --------------------------------------------------------------------------


def save_tiny_model(folder: Path, seed: int = 0) -> Path:
    from tiny_lm import tiny_llama, tiny_tokenizer

    tok = tiny_tokenizer()
    model = tiny_llama(tok, seed=seed)
    model.save_pretrained(folder)
    tok.save_pretrained(folder)
    return folder


def make_run(folder: Path, base: Path, objective: str = "dpo", dataset: str = "argilla/dpo-mix-7k",
             lora_seed: int = 1, base_name: str | None = None) -> Path:
    """A training run folder in the trainer's layout, with a LoRA adapter that changes the model."""
    import torch
    from peft import LoraConfig, get_peft_model
    from transformers import AutoModelForCausalLM

    from tiny_lm import tiny_tokenizer

    folder.mkdir(parents=True, exist_ok=True)
    model = AutoModelForCausalLM.from_pretrained(base)
    peft_model = get_peft_model(model, LoraConfig(r=4, lora_alpha=8, target_modules=["q_proj", "v_proj", "o_proj"]))
    g = torch.Generator().manual_seed(lora_seed)
    with torch.no_grad():
        for n, p in peft_model.named_parameters():
            if "lora_B" in n:
                p.copy_(torch.randn(p.shape, generator=g) * 0.5)
    peft_model.save_pretrained(folder / "adapter")
    tiny_tokenizer().save_pretrained(folder / "tokenizer")
    (folder / "run.json").write_text(json.dumps({
        "model": {"name_or_path": str(base), "revision": None, "trust_remote_code": False, "dtype": "float32"},
        "tokenizer": {"name_or_path": str(base), "chat_template": None},
        "name": folder.name, "status": "done", "weights": "adapter",
        # as llm/runner.py records them (read by mpo eval report)
        "objectives": {"po": {"name": objective, "params": {"beta": 0.05}}},
        "stages": [{"name": "po", "kind": "po", "dir": "stages/0-po"}], "datasets": [dataset],
        **({"labels": {"model": base_name}} if base_name else {})}))
    # as llm/runner.py writes it (data.train: a list of datasets; objective.params)
    (folder / "resolved_recipe.yaml").write_text(
        f"kind: llm\nname: {folder.name}\nmodel:\n  name_or_path: {base_name or base}\n"
        f"objective:\n  name: {objective}\n  params: {{beta: 0.05}}\n"
        f"data:\n  train:\n    - name: {dataset}\n      split: train\nseed: 0\n")
    (folder / "DONE").write_text(json.dumps({"status": "done"}))
    return folder


def write_instructions(path: Path, n: int = 6, seed: int = 0) -> Path:
    seen, rows, k = set(), [], seed
    while len(rows) < n:
        for s in tiny_instructions(3 * n, seed=k):
            if s not in seen and len(rows) < n:
                seen.add(s)
                rows.append({"instruction": s})
        k += 1
    path.write_text(json.dumps(rows))
    return path


def write_outputs(path: Path, pairs, generator: str) -> Path:
    path.write_text(json.dumps([{"instruction": i, "output": o, "generator": generator, "dataset": "tiny"}
                                for i, o in pairs]))
    return path


def tiny_judge_config(folder: Path, judge_model: Path, name: str = "tiny_judge") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "prompt.txt").write_text(TINY_TEMPLATE)
    cfg = {name: {
        "prompt_template": "prompt.txt",
        "fn_completions": "eval.judges.hf_local:hf_logprob_completions",
        "completions_kwargs": {"model_name": str(judge_model), "answer_tokens": ["red", "blue"], "dtype": "float32",
                               "device": "cpu", "batch_size": 4},
        "fn_completion_parser": "logprob_parser",
        "completion_parser_kwargs": {"numerator_token": "red", "denominator_tokens": ["red", "blue"],
                                     "is_binarize": False},
        "completion_key": "completions_all", "batch_size": 1}}
    import yaml

    (folder / "configs.yaml").write_text(yaml.safe_dump(cfg))
    return folder / "configs.yaml"


def scripted_judge_config(folder: Path, fn: str, name: str = "scripted") -> Path:
    import yaml

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "prompt.txt").write_text(SCRIPT_TEMPLATE)
    cfg = {name: {"prompt_template": "prompt.txt", "fn_completions": fn, "fn_completion_parser": "logprob_parser",
                  "completion_parser_kwargs": {"numerator_token": "m", "denominator_tokens": ["m", "M"],
                                               "is_binarize": False},
                  "completion_key": "completions_all", "batch_size": 1}}
    (folder / "configs.yaml").write_text(yaml.safe_dump(cfg))
    return folder / "configs.yaml"


# -- scripted judges (fn_completions taking the SCRIPT_TEMPLATE prompt) -------------------------------------


def _pair(prompt: str) -> tuple[str, str]:
    a = re.search(r"<<A>>(.*?)<</A>>", prompt, re.S).group(1)
    b = re.search(r"<<B>>(.*?)<</B>>", prompt, re.S).group(1)
    return a, b


def _answer(p_first: float) -> dict:
    p_first = min(max(p_first, 1e-12), 1 - 1e-12)
    top = [{"token": "m", "logprob": math.log(p_first)}, {"token": "M", "logprob": math.log1p(-p_first)}]
    return {"logprobs": {"content": [{"token": "m" if p_first >= 0.5 else "M", "logprob": max(t["logprob"] for t in top),
                                      "top_logprobs": top}]}, "text": "m" if p_first >= 0.5 else "M"}


def _result(answers):
    n = len(answers)
    return dict(completions=[a["text"] for a in answers], completions_all=answers, price_per_example=[0.0] * n,
                time_per_example=[0.0] * n)


SEEN_PROMPTS: list[str] = []


def prefer_marker(prompts, marker: str = "MODEL"):
    """Always prefers the output containing ``marker`` (the model's, in the tests)."""
    SEEN_PROMPTS.extend(prompts)
    out = []
    for p in prompts:
        a, b = _pair(p)
        out.append(_answer(1.0 if marker in a and marker not in b else 0.0 if marker in b and marker not in a
                           else 0.5))
    return _result(out)


def content_score(prompts):
    """A content judge indifferent to position: p(first better) = sigmoid(score(first) - score(second))."""
    def score(text):
        return sum((ord(c) * (i + 1)) % 13 for i, c in enumerate(text)) / (1 + len(text)) + 0.15 * len(text.split())

    return _result([_answer(1 / (1 + math.exp(-(score(a) - score(b))))) for a, b in map(_pair, prompts)])


FLAKY_SEEN: set = set()
FLAKY_CALLS = [0]


def flaky(prompts):
    """Fails (unreadable answer) the first time it sees every other instruction; answers thereafter."""
    out = []
    for p in prompts:
        FLAKY_CALLS[0] += 1
        q = re.search(r"Instruction: (q\d+)", p).group(1)
        if int(q[1:]) % 2 == 0 and q not in FLAKY_SEEN:
            FLAKY_SEEN.add(q)
            out.append(unreadable([p])["completions_all"][0])
        else:
            out.append(content_score([p])["completions_all"][0])
    return _result(out)


def unreadable(prompts):
    """Answers with tokens the parser does not know (every judgement fails)."""
    ans = [{"logprobs": {"content": [{"token": "x", "logprob": 0.0, "top_logprobs": [{"token": "x", "logprob": 0.0}]}]},
            "text": "x"} for _ in prompts]
    return _result(ans)


# -- assets built once per test session ---------------------------------------------------------------

_ASSETS: dict = {}


@pytest.fixture(scope="session")
def tiny_assets(tmp_path_factory):
    """Tiny base model, tiny judge model, two training runs (dpo, simpo) and an instruction file."""
    if not _ASSETS:
        root = tmp_path_factory.mktemp("eval_assets")
        base = save_tiny_model(root / "base", seed=0)
        _ASSETS.update(
            root=root, base=base, judge=save_tiny_model(root / "judge", seed=7),
            run_dpo=make_run(root / "run_dpo", base, objective="dpo", lora_seed=1, base_name="google/gemma-7b"),
            run_simpo=make_run(root / "run_simpo", base, objective="simpo", lora_seed=2, base_name="google/gemma-7b"),
            instructions=write_instructions(root / "instructions.json", n=6))
    return dict(_ASSETS)


def prefer_colour(prompts):
    """Prefers "my answer is <colour> ." (what the tiny preference data teaches) over anything else."""
    from tiny_lm import COLOURS

    def has(text):
        w = text.split()
        return w[:3] == ["my", "answer", "is"] and len(w) > 3 and w[3] in COLOURS

    out = []
    for a, b in map(_pair, prompts):
        out.append(_answer(0.5 if has(a) == has(b) else 0.95 if has(a) else 0.05))
    return _result(out)


# -- a stand-in for vLLM's OpenAI-compatible server (loopback only) ------------------------------------


class FakeOpenAIServer:
    """Answers /v1/chat/completions like `vllm serve` with logprobs: prefers the output containing MODEL.

    Records every request body. Runs on 127.0.0.1 in a thread; use as a context manager.
    """

    def __init__(self):
        import http.server
        import threading

        self.requests = []
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append({"path": self.path, "auth": self.headers.get("Authorization"), "body": body})
                text = body["messages"][-1]["content"]
                # the clf prompt lists output_1 under "m" and output_2 under "M"
                first, second = text.split('"model_identifier": "m"')[1].split('"model_identifier": "M"')
                p_m = 0.97 if "MODEL" in first and "MODEL" not in second else \
                    0.03 if "MODEL" in second and "MODEL" not in first else 0.5
                top = [{"token": "m", "logprob": math.log(p_m), "bytes": [109]},
                       {"token": "M", "logprob": math.log(1 - p_m), "bytes": [77]}]
                best = max(top, key=lambda t: t["logprob"])
                doc = {"id": "cmpl-1", "object": "chat.completion", "created": 0, "model": body["model"],
                       "choices": [{"index": 0, "finish_reason": "length",
                                    "message": {"role": "assistant", "content": best["token"]},
                                    "logprobs": {"content": [{**best, "top_logprobs": top}]}}],
                       "usage": {"prompt_tokens": 100, "completion_tokens": 1, "total_tokens": 101}}
                data = json.dumps(doc).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def offline_but_loopback(monkeypatch, tmp_path):
    """Like ``offline`` but connects to 127.0.0.1 go through (for the fake server)."""
    for k in ("HF_HUB_OFFLINE", "HF_DATASETS_OFFLINE", "TRANSFORMERS_OFFLINE"):
        monkeypatch.setenv(k, "1")
    for k in ("OPENAI_API_BASE", "OPENAI_CLIENT_CONFIG_PATH", "HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY",
              "http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    attempts = []
    real_connect = socket.socket.connect

    def guarded(self, address, *a, **k):
        if self.family in (socket.AF_INET, socket.AF_INET6) and address[0] not in ("127.0.0.1", "::1", "localhost"):
            attempts.append(address)
            raise NetworkBlocked(f"network blocked in tests: connect to {address}")
        return real_connect(self, address, *a, **k)

    monkeypatch.setattr(socket.socket, "connect", guarded)
    yield attempts
