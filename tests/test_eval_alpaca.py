"""mpo eval alpaca: alpaca_eval.evaluate with scripted judges, the checks around it, length control, offline.

Scripted judges (tests/test_eval_support.py) are Python ``fn_completions`` returning OpenAI-style
logprobs, so everything after the judge's answer is AlpacaEval's own pipeline: random output order,
``logprob_parser``, the join, ``get_winrate``, ``get_length_controlled_winrate``.
"""

import json
import random

import pytest

from eval.alpaca import judge_outputs
from mpo.cli import main
from mpo.errors import InputError

import test_eval_support as sup
from test_eval_support import offline, offline_but_loopback  # noqa: F401  (fixtures)

N = 24


def _instructions(n=N, seed=0):
    rng = random.Random(seed)
    words = ["name", "tell", "colour", "please", "one", "now", "which", "like", "good"]
    return [f"q{i}: " + " ".join(rng.choice(words) for _ in range(4)) for i in range(n)]


def _files(tmp_path, n=N, same=(), seed=0):
    """Model outputs (marked MODEL) and reference outputs; rows in ``same`` are identical in both."""
    rng = random.Random(seed + 1)
    inst = _instructions(n, seed)
    model = [(s, s.upper() if i in same else f"MODEL says {' '.join(rng.sample(sup.FILLER, 3))}")
             for i, s in enumerate(inst)]
    ref = [(s, s.upper() if i in same else f"ref says {' '.join(rng.sample(sup.FILLER, 2 + i % 4))}")
           for i, s in enumerate(inst)]
    rng.shuffle(model)  # the model file's order does not matter
    return sup.write_outputs(tmp_path / "model.json", model, "tiny-model"), \
        sup.write_outputs(tmp_path / "ref.json", ref, "tiny-ref")


def _judge(tmp_path, fn):
    return str(sup.scripted_judge_config(tmp_path / "cfg" / fn, f"test_eval_support:{fn}", name=fn))


def test_judge_that_prefers_the_model_gives_100(tmp_path, offline):
    model, ref = _files(tmp_path)
    s = judge_outputs(model, reference=str(ref), judge=_judge(tmp_path, "prefer_marker"), out_dir=tmp_path / "o")
    assert s["win_rate"] == pytest.approx(100, abs=1e-6) and s["discrete_win_rate"] == 100
    assert s["n_wins"] == s["n_total"] == N and s["n_draws"] == 0 and s["n_failed"] == 0
    assert s["standard_error"] == pytest.approx(0, abs=1e-6)
    ann = json.loads((tmp_path / "o" / "annotations.json").read_text())
    switched = sum(a["is_switched_outputs"] for a in ann if "is_switched_outputs" in a)
    assert len(ann) == N and all(a["preference"] == pytest.approx(2) for a in ann)
    assert {a["generator_2"] for a in ann} == {"tiny-model"} and {a["generator_1"] for a in ann} == {"tiny-ref"}
    assert 0 < switched < N or "is_switched_outputs" not in ann[0]  # the judge saw the model in both positions
    assert offline == []


def test_swapping_model_and_reference_complements(tmp_path, offline):
    model, ref = _files(tmp_path)
    judge = _judge(tmp_path, "content_score")
    a = judge_outputs(model, reference=str(ref), judge=judge, out_dir=tmp_path / "ab")
    b = judge_outputs(ref, reference=str(model), judge=judge, out_dir=tmp_path / "ba")
    assert 5 < a["win_rate"] < 95  # a judge with real opinions, not a constant
    assert a["win_rate"] + b["win_rate"] == pytest.approx(100, abs=1e-9)
    assert a["standard_error"] == pytest.approx(b["standard_error"], rel=1e-9)
    assert a["n_wins"] == b["n_wins_base"] and a["n_total"] == b["n_total"] == N


def test_identical_outputs_are_draws_without_asking(tmp_path, offline):
    same = {0, 3, 7, 11, 19}
    model, ref = _files(tmp_path, same=same)
    sup.SEEN_PROMPTS.clear()
    s = judge_outputs(model, reference=str(ref), judge=_judge(tmp_path, "prefer_marker"), out_dir=tmp_path / "o")
    assert s["n_draws"] == len(same) and s["n_total"] == N
    assert len(sup.SEEN_PROMPTS) == N - len(same)       # identical pairs never reach the judge
    assert s["win_rate"] == pytest.approx(100 * (N - len(same) + 0.5 * len(same)) / N, abs=1e-6)
    ann = json.loads((tmp_path / "o" / "annotations.json").read_text())
    inst = _instructions()
    assert [a["instruction"] for a in ann] == inst     # the reference's order, every row kept
    assert [a["preference"] for a in ann if inst.index(a["instruction"]) in same] == [1.5] * len(same)


def test_mismatched_instructions_are_an_error(tmp_path, offline):
    model, ref = _files(tmp_path)
    rows = json.loads(model.read_text())
    dropped = rows.pop(4)["instruction"]
    model.write_text(json.dumps(rows))
    with pytest.raises(InputError, match=r"1 reference instruction\(s\) have no model output: " + repr(dropped)):
        judge_outputs(model, reference=str(ref), judge=_judge(tmp_path, "prefer_marker"), out_dir=tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_failed_judgements_fail_loudly_and_are_retried(tmp_path, offline, capsys):
    model, ref = _files(tmp_path, n=6)
    bad = _judge(tmp_path, "unreadable")
    out = tmp_path / "o"
    rc = main(["eval", "alpaca", str(model), "--reference", str(ref), "--judge", bad, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "no readable answer for 6 of 6" in err and "--allow-failed" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False and s["n_failed"] == 6 and len(s["failed_instructions"]) == 6
    cache = json.loads(next(out.glob("annotations_cache_*.json")).read_text())
    assert all(r["preference"] not in (-1, None) for r in cache)  # failures are not cached: a rerun asks again
    rc = main(["eval", "alpaca", str(model), "--reference", str(ref), "--judge", bad, "--out", str(out),
               "--allow-failed"])
    s = json.loads((out / "summary.json").read_text())
    assert rc == 0 and s["complete"] is True and s["n_failed"] == 6 and s["n_total"] == 0 and s["win_rate"] is None
    assert "failed judgements  6" in capsys.readouterr().out


def test_rerun_retries_exactly_the_failed_judgements(tmp_path, offline):
    model, ref = _files(tmp_path, n=10)
    judge = _judge(tmp_path, "flaky")
    sup.FLAKY_SEEN.clear()
    with pytest.raises(InputError, match="no readable answer for"):
        judge_outputs(model, reference=str(ref), judge=judge, out_dir=tmp_path / "o")
    first = json.loads((tmp_path / "o" / "summary.json").read_text())
    n_bad = first["n_failed"]
    assert 0 < n_bad < 10 and first["n_total"] == 10 - n_bad
    calls_before = sup.FLAKY_CALLS[0]
    s = judge_outputs(model, reference=str(ref), judge=judge, out_dir=tmp_path / "o")
    assert sup.FLAKY_CALLS[0] - calls_before == n_bad          # only the failed ones were asked again
    assert s["complete"] and s["n_failed"] == 0 and s["n_total"] == 10


def test_cli_writes_row_annotations_summary(tmp_path, offline, capsys):
    model, ref = _files(tmp_path)
    judge = _judge(tmp_path, "content_score")
    rc = main(["eval", "alpaca", str(model), "--reference", str(ref), "--judge", judge,
               "--label", "objective=DPO", "--label", "dataset=tiny"])
    out = capsys.readouterr().out
    folder = tmp_path / "alpaca_eval" / "content_score"
    assert rc == 0 and "win rate" in out and "length-controlled  not reported: the evaluation has 24" in out
    for f in ("leaderboard.csv", "annotations.json", "summary.json", "judge/content_score/configs.yaml"):
        assert (folder / f).is_file()
    lb = (folder / "leaderboard.csv").read_text().splitlines()
    assert len(lb) == 2 and lb[0].startswith("model,win_rate,standard_error") and lb[1].startswith("tiny-model,")
    s = json.loads((folder / "summary.json").read_text())
    assert s["labels"] == {"objective": "DPO", "dataset": "tiny"} and s["length_controlled_winrate"] is None
    assert s["model_outputs"]["sha256"] and s["reference"]["sha256"] and s["judge"]["digest"]
    # a rerun is answered from AlpacaEval's cache: the judge is not asked again
    sup.SEEN_PROMPTS.clear()
    judge2 = _judge(tmp_path, "prefer_marker")
    judge_outputs(model, reference=str(ref), judge=judge2, out_dir=tmp_path / "p")
    n_first = len(sup.SEEN_PROMPTS)
    judge_outputs(model, reference=str(ref), judge=judge2, out_dir=tmp_path / "p")
    assert n_first == N and len(sup.SEEN_PROMPTS) == N


def test_official_reference_offline_is_a_clear_error(tmp_path, offline, capsys):
    model, _ = _files(tmp_path, n=4)
    rc = main(["eval", "alpaca", str(model), "--judge", _judge(tmp_path, "prefer_marker")])
    err = capsys.readouterr().err
    assert rc == 2 and "official AlpacaEval set is not available" in err and "--reference FILE" in err
    assert offline == []  # offline mode: the Hub was not even tried


def test_length_control_required_but_invalid(tmp_path, offline):
    model, ref = _files(tmp_path, n=6)
    with pytest.raises(InputError, match="required but cannot be computed: the evaluation has 6 instructions"):
        judge_outputs(model, reference=str(ref), judge=_judge(tmp_path, "prefer_marker"), out_dir=tmp_path / "o",
                      length_controlled="require")


# -- length control on an 805-instruction set (synthetic official files) ------------------------------------


def _official_files(tmp_path, n=805):
    """A stand-in for alpaca_eval_gpt4_baseline.json and df_gamed.csv with the columns AlpacaEval's GLM reads."""
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(0)
    inst = [f"official question {i}" for i in range(n)]
    ref = [(s, "reference answer " + "word " * int(rng.integers(5, 60))) for s in inst]
    model = [(s, "MODEL answer " + "word " * int(rng.integers(5, 90))) for s in inst]
    official = sup.write_outputs(tmp_path / "alpaca_eval_gpt4_baseline.json", ref, "gpt4_1106_preview")
    model_f = sup.write_outputs(tmp_path / "model.json", model, "tiny-model")
    lc = tmp_path / "lc"
    lc.mkdir()
    diff = rng.normal(size=n)
    rows = []
    for m, sign in (("gamed_verbose", 1.0), ("gamed_concise", -1.0)):
        d = rng.normal(size=n) + 2 * sign
        pref = 1 / (1 + np.exp(-(0.8 * np.tanh(d / 2) + 0.3 * diff)))
        rows.append(pd.DataFrame({"model": m, "index": np.arange(n), "instruction_difficulty": diff,
                                  "preference": pref, "std_delta_len": d, "not_gamed_baseline": False}))
    pd.concat(rows, ignore_index=True).to_csv(lc / "df_gamed.csv", index=False)
    return model_f, official, lc


@pytest.mark.slow
def test_length_controlled_on_the_official_instructions(tmp_path, offline):
    model, official, lc = _official_files(tmp_path)
    judge = _judge(tmp_path, "content_score")
    s = judge_outputs(model, reference=str(official), judge=judge, out_dir=tmp_path / "o", official_set=str(official),
                      lc_files=str(lc))
    assert s["length_controlled_reason"] is None and s["n_total"] == 805
    assert 0 < s["length_controlled_winrate"] < 100 and 0 < s["lc_standard_error"] < s["standard_error"]
    assert s["length_control"]["lc_file"]["source"] == "local" and s["length_control"]["lc_file"]["sha256"]
    ann = json.loads((tmp_path / "o" / "annotations.json").read_text())
    assert [a["index"] for a in ann] == list(range(805)) and all(0 <= a["glm_preference"] <= 1 for a in ann)
    # the GLM's weights go to the run's folder, not into alpaca_eval's installed package
    assert (tmp_path / "o" / "lc_weights" / "length_controlled_v1" / "baseline_gpt4_1106_preview.csv").is_file()

    # the same 805 instructions in another order: the GLM would mis-index difficulty, so no LC, and why
    rows = json.loads(official.read_text())
    random.Random(1).shuffle(rows)
    shuffled = tmp_path / "shuffled_ref.json"
    shuffled.write_text(json.dumps(rows))
    s2 = judge_outputs(model, reference=str(shuffled), judge=judge, out_dir=tmp_path / "o2",
                       official_set=str(official), lc_files=str(lc))
    assert s2["length_controlled_winrate"] is None and "in another order" in s2["length_controlled_reason"]
    assert s2["win_rate"] == pytest.approx(s["win_rate"], abs=1e-9)   # the win rate itself does not care

    # official instructions but no df_gamed.csv here and no Hub: said plainly
    s3 = judge_outputs(model, reference=str(official), judge=judge, out_dir=tmp_path / "o3",
                       official_set=str(official))
    assert s3["length_controlled_winrate"] is None and "df_gamed.csv is not available" in s3["length_controlled_reason"]
    assert offline == []


def test_vllm_judge_config_against_an_openai_compatible_server(tmp_path, offline_but_loopback, monkeypatch):
    """The thesis's judge config, unchanged but for the URL, through AlpacaEval's openai_completions to a fake
    `vllm serve` on 127.0.0.1: the requests are what vLLM expects and the logprobs become weighted preferences."""
    model, ref = _files(tmp_path, n=8, same={2})
    monkeypatch.setenv("OPENAI_API_KEY", "token-abc123")
    with sup.FakeOpenAIServer() as server:
        s = judge_outputs(model, reference=str(ref), judge="vllm_llama31_70b", judge_base_url=server.url,
                          out_dir=tmp_path / "o")
    assert len(server.requests) == 7                              # the identical pair is not sent
    req = server.requests[0]
    assert req["path"] == "/v1/chat/completions" and req["auth"] == "Bearer token-abc123"
    body = req["body"]
    assert body["model"] == "meta-llama/Llama-3.1-70B-Instruct" and body["max_tokens"] == 1
    assert body["logprobs"] is True and body["top_logprobs"] == 5 and body["temperature"] == 1
    assert [m["role"] for m in body["messages"]] == ["system", "user"]   # AlpacaEval's ChatML -> messages
    assert s["judge"]["weighted"] and s["n_total"] == 8 and s["n_draws"] == 1
    assert s["win_rate"] == pytest.approx(100 * (7 * 0.97 + 0.5) / 8, abs=1e-6)
    assert offline_but_loopback == []
