"""Judge configs (shipped, alpaca_eval's, files) and the local Hugging Face judge's completion function."""

import math

import pytest
import yaml

from eval import judges
from eval.judges import load_judge
from mpo.errors import ConfigError

from test_eval_support import offline, tiny_assets, tiny_judge_config  # noqa: F401  (fixtures)


def test_shipped_judges_resolve(tmp_path):
    assert {"local_hf", "vllm_llama31_70b", "vllm_local_llama31_70b"} <= set(judges.SHIPPED)
    local = load_judge("local_hf")
    assert local.weighted and local.fn_completions is not None
    assert local.fn_completions_name == "eval.judges.hf_local:hf_logprob_completions"
    assert "{output_1}" in local.prompt and "m or M" in local.prompt  # alpaca_eval's own clf prompt
    vllm = load_judge("vllm_llama31_70b")
    assert vllm.weighted and vllm.fn_completions is None and vllm.fn_completions_name == "openai_completions"
    assert vllm.config["completions_kwargs"]["model_name"] == "meta-llama/Llama-3.1-70B-Instruct"
    assert any("OPENAI_API_KEY" in n for n in vllm.notes)
    assert vllm.prompt_sha256 == local.prompt_sha256  # same AlpacaEval 2 prompt as the GPT-4 Turbo judge
    assert not load_judge("vllm_local_llama31_70b").weighted
    gpt4 = load_judge("weighted_alpaca_eval_gpt4_turbo")  # alpaca_eval's own OpenAI judge, by name
    assert gpt4.origin == "alpaca_eval" and gpt4.weighted and gpt4.prompt_sha256 == local.prompt_sha256
    path = local.write(tmp_path)
    written = yaml.safe_load(path.read_text())
    assert list(written) == ["local_hf"] and "fn_completions" not in written["local_hf"]
    assert (tmp_path / "judge" / "local_hf" / "alpaca_eval_clf.txt").read_text() == local.prompt


def test_overrides_and_digest():
    a = load_judge("local_hf")
    b = load_judge("local_hf", model="/models/other")
    c = load_judge("local_hf", overrides=["completions_kwargs.batch_size=16"])
    assert b.config["completions_kwargs"]["model_name"] == "/models/other"
    assert c.config["completions_kwargs"]["batch_size"] == 16
    assert len({a.digest, b.digest, c.digest}) == 3  # a changed judge never reuses another's annotation cache
    d = load_judge("vllm_llama31_70b", base_url="http://node7:8000/v1")
    assert d.config["completions_kwargs"]["client_kwargs"]["base_url"] == "http://node7:8000/v1"


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="Did you mean 'local_hf'"):
        load_judge("local_hf_")
    with pytest.raises(ConfigError, match="completions_kwargs.batch_sise: not an argument.*Did you mean 'batch_size'"):
        load_judge("local_hf", overrides=["completions_kwargs.batch_sise=2"])
    with pytest.raises(ConfigError, match="prompt_templat.*Did you mean 'prompt_template'"):
        load_judge("local_hf", overrides=["prompt_templat=x.txt"])
    cfg = tmp_path / "j" / "configs.yaml"
    cfg.parent.mkdir()
    cfg.write_text(yaml.safe_dump({"j": {"prompt_template": "missing.txt", "fn_completions": "openai_completions"}}))
    with pytest.raises(ConfigError, match="missing.txt' is not a file"):  # alpaca_eval would use the string as prompt
        load_judge(str(cfg))
    cfg.write_text(yaml.safe_dump({"j": {"prompt_template": "alpaca_eval_clf_gpt4_turbo/alpaca_eval_clf.txt",
                                         "fn_completions": "no_such_module:fn"}}))
    with pytest.raises(ConfigError, match="cannot be imported"):
        load_judge(str(cfg))


# -- the local HF judge ---------------------------------------------------------------------------------


def _direct_logprobs(model_dir, prompts, tokens):
    """Reference: render each prompt alone, one forward pass, log-softmax at the last position."""
    import torch
    from alpaca_eval.utils import prompt_to_chatml
    from transformers import AutoModelForCausalLM, AutoTokenizer

    tok = AutoTokenizer.from_pretrained(model_dir)
    model = AutoModelForCausalLM.from_pretrained(model_dir).eval()
    ids = [tok.convert_tokens_to_ids(t) for t in tokens]
    out = []
    for p in prompts:
        text = tok.apply_chat_template(prompt_to_chatml(p), add_generation_prompt=True, tokenize=False)
        x = tok(text, add_special_tokens=False, return_tensors="pt")
        with torch.no_grad():
            lp = torch.log_softmax(model(**x).logits[0, -1].float(), -1)
        out.append([float(lp[i]) for i in ids])
    return out


def test_hf_judge_returns_answer_token_logprobs(tiny_assets, offline):
    from eval.judges.hf_local import hf_logprob_completions
    from test_eval_support import TINY_TEMPLATE

    prompts = [TINY_TEMPLATE.format(instruction=f"name a colour {'now ' * k}", output_1="red", output_2="cat dog " * k)
               for k in range(5)]
    kw = dict(model_name=str(tiny_assets["judge"]), answer_tokens=["red", "blue"], dtype="float32", device="cpu")
    res4 = hf_logprob_completions(prompts, batch_size=4, **kw)   # batched, left-padded, prompts of 5 lengths
    res1 = hf_logprob_completions(prompts, batch_size=1, **kw)
    want = _direct_logprobs(tiny_assets["judge"], prompts, ["red", "blue"])
    assert set(res4) == {"completions", "completions_all", "price_per_example", "time_per_example"}
    for r4, r1, w in zip(res4["completions_all"], res1["completions_all"], want):
        got4 = [t["logprob"] for t in r4["logprobs"]["content"][0]["top_logprobs"]]
        got1 = [t["logprob"] for t in r1["logprobs"]["content"][0]["top_logprobs"]]
        assert got4 == pytest.approx(w, abs=1e-4) and got1 == pytest.approx(w, abs=1e-4)
        assert [t["token"] for t in r4["logprobs"]["content"][0]["top_logprobs"]] == ["red", "blue"]
        assert all(v < 0 for v in got4) and sum(math.exp(v) for v in got4) < 1  # full-vocabulary log-softmax
    # AlpacaEval's parser reads it into a weighted preference in (1, 2)
    from alpaca_eval.completion_parsers import logprob_parser

    pref = logprob_parser(res4["completions_all"][0], numerator_token="red", denominator_tokens=["red", "blue"],
                          is_binarize=False)[0]
    p_first = math.exp(want[0][0]) / (math.exp(want[0][0]) + math.exp(want[0][1]))
    assert pref == pytest.approx(2 - p_first, abs=1e-5) and 1 < pref < 2


def test_hf_judge_checks_answer_tokens(tiny_assets, offline):
    from eval.judges.hf_local import hf_logprob_completions

    kw = dict(model_name=str(tiny_assets["judge"]), dtype="float32", device="cpu")
    with pytest.raises(ConfigError, match="'m' is not in the judge's vocabulary"):
        hf_logprob_completions(["<|im_start|>user\nx\n<|im_end|>"], answer_tokens=["m", "M"], **kw)
    with pytest.raises(ConfigError, match="'red blue' is 2 tokens"):
        hf_logprob_completions(["<|im_start|>user\nx\n<|im_end|>"], answer_tokens=["red blue", "cat"], **kw)


def test_hf_judge_too_long_prompt_gets_no_preference(tiny_assets, offline):
    from alpaca_eval.completion_parsers import logprob_parser

    from eval.judges.hf_local import hf_logprob_completions

    long = "<|im_start|>user\n" + "red " * 400 + "\n<|im_end|>"   # past the tiny model's 128 positions
    res = hf_logprob_completions([long, "<|im_start|>user\nred\n<|im_end|>"], model_name=str(tiny_assets["judge"]),
                                 answer_tokens=["red", "blue"], dtype="float32", device="cpu")
    kw = dict(numerator_token="red", denominator_tokens=["red", "blue"], is_binarize=False)
    assert math.isnan(logprob_parser(res["completions_all"][0], **kw)[0])
    assert 1 < logprob_parser(res["completions_all"][1], **kw)[0] < 2
