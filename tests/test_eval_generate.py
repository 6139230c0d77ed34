"""mpo eval generate: a tiny LM (+ LoRA) writes AlpacaEval-format outputs, batched, resumable, offline."""

import json
import shutil

import pytest

from eval.generate import GenerationSettings, ModelSource, generate_outputs, spec_from_run
from mpo.cli import main
from mpo.errors import ConfigError, FileFormatError

from test_eval_support import offline, tiny_assets  # noqa: F401  (fixtures)

SETTINGS = dict(max_new_tokens=6, batch_size=4)


def _outputs(folder):
    return json.loads((folder / "model_outputs.json").read_text())


def _instr(tiny_assets):
    return json.loads(tiny_assets["instructions"].read_text())


def test_run_folder_to_alpaca_eval_format(tiny_assets, offline, tmp_path, capsys):
    run, out = tiny_assets["run_dpo"], tmp_path / "gen"
    rc = main(["eval", "generate", "--run", str(run), "--instructions", str(tiny_assets["instructions"]),
               "--max-new-tokens", "6", "--batch-size", "4", "--out", str(out), "--device", "cpu"])
    assert rc == 0 and "6 outputs of run_dpo" in capsys.readouterr().out
    recs = _outputs(out)
    assert [r["instruction"] for r in recs] == [r["instruction"] for r in _instr(tiny_assets)]  # input order kept
    assert all(set(r) == {"instruction", "output", "generator", "dataset"} for r in recs)
    assert {r["generator"] for r in recs} == {"run_dpo"} and {r["dataset"] for r in recs} == {"instructions"}
    assert all(isinstance(r["output"], str) and r["output"] for r in recs)
    meta = json.loads((out / "generation.json").read_text())
    assert meta["complete"] and meta["n"] == 6 and meta["settings"]["max_new_tokens"] == 6
    assert meta["generation_config"]["do_sample"] is False and meta["generation_config"]["max_new_tokens"] == 6
    assert meta["model"]["adapter"].endswith("adapter") and len(meta["model"]["adapter_sha256"]) == 64
    assert meta["model"]["tokenizer"].endswith("tokenizer")  # the run's saved tokenizer is preferred
    assert meta["example_prompt"].startswith("<|user|> ") and meta["example_prompt"].endswith("<|assistant|> ")
    assert "{% for m in messages %}" in meta["chat_template"]
    assert meta["instructions"]["sha256"] and offline == []  # nothing tried the network


def test_adapter_changes_outputs_and_batching_does_not(tiny_assets, offline, tmp_path):
    inst = _instr(tiny_assets)
    base = ModelSource(str(tiny_assets["base"]), dtype="float32")
    spec = spec_from_run(tiny_assets["run_dpo"])
    a = generate_outputs(spec, inst, tmp_path / "a", GenerationSettings(**SETTINGS), name="a", device="cpu")
    b = generate_outputs(spec, inst, tmp_path / "b", GenerationSettings(max_new_tokens=6, batch_size=1), name="a",
                         device="cpu")
    c = generate_outputs(base, inst, tmp_path / "c", GenerationSettings(**SETTINGS), name="c", device="cpu")
    unmerged = generate_outputs(spec, inst, tmp_path / "d", GenerationSettings(**SETTINGS, merge_adapter=False),
                                name="a", device="cpu")
    out = {k: [r["output"] for r in _outputs(tmp_path / k)] for k in "abcd"}
    assert out["a"] == out["b"]          # left-padded batches give what one-by-one greedy decoding gives
    assert out["a"] == out["d"]          # merged LoRA == LoRA applied on the fly
    assert out["a"] != out["c"]          # the adapter was applied
    assert a["fingerprint"] != b["fingerprint"] != c["fingerprint"] and unmerged["complete"]


def test_model_generation_defaults_are_not_inherited(tiny_assets, offline, tmp_path):
    """A base model whose generation_config.json asks for hot sampling still decodes greedily, as recorded."""
    from transformers import GenerationConfig

    hot = tmp_path / "hot"
    shutil.copytree(tiny_assets["base"], hot)
    GenerationConfig(do_sample=True, temperature=50.0, top_k=0, repetition_penalty=5.0).save_pretrained(hot)
    inst = _instr(tiny_assets)
    s = GenerationSettings(**SETTINGS)
    generate_outputs(ModelSource(str(hot)), inst, tmp_path / "x", s, name="x", device="cpu")
    generate_outputs(ModelSource(str(tiny_assets["base"])), inst, tmp_path / "y", s, name="x", device="cpu")
    assert _outputs(tmp_path / "x") == _outputs(tmp_path / "y")


def test_interrupted_generation_resumes(tiny_assets, offline, tmp_path):
    inst = _instr(tiny_assets)
    spec = spec_from_run(tiny_assets["run_simpo"])
    settings = GenerationSettings(max_new_tokens=6, batch_size=2, do_sample=True, temperature=1.5, seed=3)
    ref = generate_outputs(spec, inst, tmp_path / "full", settings, name="s", device="cpu")

    class Stop(Exception):
        pass

    def stop_after_two(b, n_done):
        if n_done >= 4:
            raise Stop

    out = tmp_path / "cut"
    with pytest.raises(Stop):
        generate_outputs(spec, inst, out, settings, name="s", device="cpu", on_batch=stop_after_two)
    assert not (out / "model_outputs.json").exists()          # nothing half-finished looks finished
    partial = (out / "model_outputs.partial.jsonl").read_text().splitlines()
    assert len(partial) == 1 + 4                               # header + two batches of two
    with open(out / "model_outputs.partial.jsonl", "a") as f:  # a torn line, as a kill mid-write leaves
        f.write('{"i": 5, "outp')
    seen = []
    meta = generate_outputs(spec, inst, out, settings, name="s", device="cpu", on_batch=lambda b, n: seen.append(b))
    assert meta["resumed_with"] == 4 and meta["generated_now"] == 2 and len(seen) == 1
    assert _outputs(out) == _outputs(tmp_path / "full")       # same outputs as the uninterrupted run (sampled!)
    assert not (out / "model_outputs.partial.jsonl").exists() and meta["fingerprint"] == ref["fingerprint"]
    again = generate_outputs(spec, inst, out, settings, name="s", device="cpu", on_batch=lambda b, n: seen.append(b))
    assert again["fingerprint"] == meta["fingerprint"] and len(seen) == 1  # complete: nothing regenerated


def test_changed_settings_do_not_mix(tiny_assets, offline, tmp_path):
    inst = _instr(tiny_assets)
    spec = spec_from_run(tiny_assets["run_dpo"])
    out = tmp_path / "o"

    def stop(b, n):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate_outputs(spec, inst, out, GenerationSettings(**SETTINGS), name="a", device="cpu", on_batch=stop)
    other = GenerationSettings(max_new_tokens=7, batch_size=4)
    with pytest.raises(ConfigError, match="different settings.*--restart"):
        generate_outputs(spec, inst, out, other, name="a", device="cpu")
    generate_outputs(spec, inst, out, other, name="a", device="cpu", restart=True)
    with pytest.raises(ConfigError, match="exists and was made with other settings.*--overwrite"):
        generate_outputs(spec, inst, out, GenerationSettings(**SETTINGS), name="a", device="cpu")
    meta = generate_outputs(spec, inst, out, GenerationSettings(**SETTINGS), name="a", device="cpu", overwrite=True)
    assert meta["settings"]["max_new_tokens"] == 6


def test_run_folder_contract_errors(tiny_assets, offline, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(tiny_assets["run_dpo"], run)
    doc = json.loads((run / "run.json").read_text())
    doc["model"]["trust_remote_code"] = True
    (run / "run.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="trust_remote_code is true.*--trust-remote-code"):
        spec_from_run(run)
    assert spec_from_run(run, trust_remote_code=True).trust_remote_code
    del doc["model"]["name_or_path"]
    (run / "run.json").write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match="missing key 'model.name_or_path'"):
        spec_from_run(run, trust_remote_code=True)
    doc["model"]["name_or_path"] = str(tiny_assets["base"])
    doc["status"] = "running"
    (run / "run.json").write_text(json.dumps(doc))
    (run / "DONE").unlink()
    with pytest.raises(ConfigError, match="unfinished.*mpo train RECIPE.*stages/<stage>/adapter"):
        spec_from_run(run, trust_remote_code=True)
    shutil.rmtree(run / "adapter")
    assert main(["eval", "generate", "--run", str(run), "--instructions", str(tiny_assets["instructions"])]) == 2
    assert main(["eval", "generate", "--run", str(tmp_path), "--instructions", str(tiny_assets["instructions"])]) == 2
    err = capsys.readouterr().err
    assert "no run.json" in err and "--model NAME_OR_PATH" in err


def test_full_fine_tuning_run_folder(tiny_assets, offline, tmp_path):
    """weights: "model" -> RUN_DIR/model/ holds the weights; no adapter."""
    run = tmp_path / "full"
    shutil.copytree(tiny_assets["run_dpo"], run)
    shutil.rmtree(run / "adapter")
    shutil.copytree(tiny_assets["base"], run / "model")
    doc = json.loads((run / "run.json").read_text())
    doc["weights"] = "model"
    (run / "run.json").write_text(json.dumps(doc))
    spec = spec_from_run(run)
    assert spec.adapter is None and spec.name_or_path == str(run / "model")
    generate_outputs(spec, _instr(tiny_assets), tmp_path / "o", GenerationSettings(**SETTINGS), name="f",
                     device="cpu")
    generate_outputs(ModelSource(str(tiny_assets["base"])), _instr(tiny_assets), tmp_path / "b",
                     GenerationSettings(**SETTINGS), name="f", device="cpu")
    assert _outputs(tmp_path / "o") == _outputs(tmp_path / "b")


def test_tokenizer_without_chat_template_is_an_error(tiny_assets, offline, tmp_path):
    plain = tmp_path / "plain"
    shutil.copytree(tiny_assets["base"], plain)
    cfg = json.loads((plain / "tokenizer_config.json").read_text())
    cfg.pop("chat_template", None)
    (plain / "tokenizer_config.json").write_text(json.dumps(cfg))
    (plain / "chat_template.jinja").unlink(missing_ok=True)
    with pytest.raises(ConfigError, match="no chat template; pass --chat-template"):
        generate_outputs(ModelSource(str(plain)), _instr(tiny_assets), tmp_path / "o", GenerationSettings(**SETTINGS),
                         name="p", device="cpu")
    tpl = tmp_path / "t.jinja"
    tpl.write_text("{% for m in messages %}<|user|> {{ m['content'] }} {% endfor %}<|assistant|> ")
    meta = generate_outputs(ModelSource(str(plain), chat_template=tpl.read_text()), _instr(tiny_assets)[:2],
                            tmp_path / "o", GenerationSettings(**SETTINGS), name="p", device="cpu")
    assert meta["chat_template"] == tpl.read_text()


def test_official_set_offline_says_how_to_proceed(offline, capsys, tmp_path):
    rc = main(["eval", "generate", "--model", "some/model", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "official AlpacaEval set is not available" in err and "--instructions FILE" in err


def test_template_that_refuses_a_system_prompt(tiny_assets, offline, tmp_path):
    tpl = ("{% for m in messages %}{% if m['role'] == 'system' %}{{ raise_exception('System role not supported') }}"
           "{% endif %}<|user|> {{ m['content'] }} {% endfor %}<|assistant|> ")
    spec = ModelSource(str(tiny_assets["base"]), chat_template=tpl)
    with pytest.raises(ConfigError, match="cannot render an instruction with --system-prompt.*System role not supported"):
        generate_outputs(spec, _instr(tiny_assets), tmp_path / "o",
                         GenerationSettings(**SETTINGS, system_prompt="be brief"), name="p", device="cpu")
    assert not (tmp_path / "o" / "model_outputs.partial.jsonl").exists()
