"""Bad input to `mpo eval generate|alpaca|report` is refused before work starts: exit status 2, a message
naming the option or file and the fix, no traceback, nothing written (mpo/inputs.py and llm/checks.py, shared with `mpo train`)."""

from __future__ import annotations

import json

import pytest

from mpo.cli import main

import test_eval_support as sup
from test_eval_support import offline  # noqa: F401  (fixture)


def _run(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


@pytest.fixture
def instructions(tmp_path):
    p = tmp_path / "ins.json"
    p.write_text(json.dumps([{"instruction": "name a colour"}, {"instruction": "tell me one"}]))
    return p


@pytest.mark.parametrize("option, match", [
    (["--top-k", "-1"], "--top-k must be an integer >= 0"),
    (["--seed", "-5", "--sample"], "--seed must be an integer >= 0"),
    (["--temperature", "-1"], "--temperature: expected a finite number > 0"),
    (["--temperature", "nan", "--sample"], "--temperature: expected a finite number > 0"),
    (["--max-new-tokens", "0"], "--max-new-tokens must be an integer >= 1"),
    (["--batch-size", "-2"], "--batch-size must be an integer >= 1"),
    (["--top-p", "1.5"], "--top-p: expected a finite number"),
    (["--limit", "0"], "--limit must be at least 1"),
])
def test_generate_options_out_of_range(tmp_path, instructions, capsys, offline, option, match):
    rc, err = _run(["eval", "generate", "--model", str(tmp_path / "m"), "--instructions", str(instructions),
                    "--out", str(tmp_path / "out"), *option], capsys)
    assert rc == 2 and match in err
    assert not (tmp_path / "out").exists()


def test_generate_unreadable_inputs(tmp_path, instructions, capsys, offline):
    base = ["eval", "generate", "--out", str(tmp_path / "out")]
    folder = tmp_path / "folder.json"
    folder.mkdir()
    rc, err = _run(base + ["--model", "m", "--instructions", str(folder)], capsys)
    assert rc == 2 and "folder.json is a folder, expected a file" in err
    latin = tmp_path / "latin.json"
    latin.write_bytes(json.dumps([{"instruction": "caf\u00e9"}], ensure_ascii=False).encode("latin-1"))
    rc, err = _run(base + ["--model", "m", "--instructions", str(latin)], capsys)
    assert rc == 2 and "latin.json: not UTF-8 text" in err
    rc, err = _run(base + ["--model", "m", "--instructions", str(instructions), "--chat-template", str(folder)], capsys)
    assert rc == 2 and "--chat-template: " in err and "is a folder" in err
    rc, err = _run(base + ["--model", str(tmp_path / "nope"), "--instructions", str(instructions)], capsys)
    assert rc == 2 and "--model: " in err and "no such model folder" in err
    assert not (tmp_path / "out").exists()


def test_generate_refuses_pickled_adapter_and_remote_code(tmp_path, instructions, capsys, offline):
    model = tmp_path / "model"
    model.mkdir()
    (model / "config.json").write_text(json.dumps({"model_type": "llama"}))
    (model / "model.safetensors").write_bytes(b"")
    adapter = tmp_path / "adapter"
    adapter.mkdir()
    (adapter / "adapter_config.json").write_text("{}")
    (adapter / "adapter_model.bin").write_bytes(b"\x80\x04N.")
    base = ["eval", "generate", "--instructions", str(instructions), "--out", str(tmp_path / "out")]
    rc, err = _run(base + ["--model", str(model), "--adapter", str(adapter)], capsys)
    assert rc == 2 and "only as a pickle (adapter_model.bin)" in err and "weights_only" not in err
    (model / "config.json").write_text(json.dumps({"model_type": "my_lm", "auto_map": {"AutoModelForCausalLM": "x.Y"}}))
    rc, err = _run(base + ["--model", str(model)], capsys)
    assert rc == 2 and "needs code from the model repository" in err and "--trust-remote-code" in err
    assert not (tmp_path / "out").exists()
    # the run.json contract: a run folder's adapter is checked the same way
    run = tmp_path / "run"
    (run / "adapter").mkdir(parents=True)
    (run / "adapter" / "adapter_config.json").write_text("{}")
    (run / "adapter" / "adapter_model.bin").write_bytes(b"")
    (run / "run.json").write_text(json.dumps({"status": "done", "model": {"name_or_path": str(model)},
                                              "tokenizer": {"name_or_path": str(model)}}))
    (run / "DONE").write_text("{}")
    rc, err = _run(["eval", "generate", "--run", str(run), "--instructions", str(instructions)], capsys)
    assert rc == 2 and "only as a pickle" in err


def test_judge_names_never_leave_the_output_folder(tmp_path, capsys, offline):
    cfg = sup.scripted_judge_config(tmp_path / "cfg", "test_eval_support:prefer_marker", name="../../escaped")
    (tmp_path / "m").mkdir()
    model = sup.write_outputs(tmp_path / "m" / "model.json", [("a", "x")], "tiny-model")
    ref = sup.write_outputs(tmp_path / "ref.json", [("a", "y")], "tiny-ref")
    rc, err = _run(["eval", "alpaca", str(model), "--reference", str(ref), "--judge", str(cfg)], capsys)
    assert rc == 2 and "the judge's name" in err and "single plain name" in err
    assert not (tmp_path / "escaped").exists() and not (tmp_path / "m" / "alpaca_eval").exists()


def test_alpaca_and_report_options(tmp_path, capsys, offline):
    f = tmp_path / "o.json"
    f.write_text('[{"instruction": "a", "output": "b", "generator": "g"}]')
    rc, err = _run(["eval", "alpaca", str(f), "--reference", str(tmp_path), "--judge", "local_hf"], capsys)
    assert rc == 2 and "--reference" in err and "is a folder" in err
    rc, err = _run(["eval", "alpaca", str(f), "--reference", str(f), "--seed", "-1"], capsys)
    assert rc == 2 and "--seed must be an integer in [0, 2**32)" in err
    rc, err = _run(["eval", "report", str(f), "--digits", "-1"], capsys)
    assert rc == 2 and "--digits must be an integer in [0, 10]" in err
