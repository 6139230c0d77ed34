"""The README's command sequence after `mpo train`, on CPU with the network blocked: tiny runs -> report.

mpo eval generate (two training-run folders and a base-model reference) -> mpo eval alpaca with the local
Hugging Face judge (a tiny random Llama, log-probabilities of its two answer tokens) -> mpo eval report.
"""

import json
import shutil

import pytest

from mpo.cli import main

from test_eval_support import offline, tiny_assets, tiny_judge_config  # noqa: F401  (fixtures)


@pytest.mark.slow
def test_generate_judge_report_offline(tiny_assets, offline, tmp_path, capsys):
    inst = str(tiny_assets["instructions"])
    runs = {}
    for name in ("run_dpo", "run_simpo"):
        runs[name] = tmp_path / name
        shutil.copytree(tiny_assets[name], runs[name])
        assert main(["eval", "generate", "--run", str(runs[name]), "--instructions", inst, "--max-new-tokens", "6",
                     "--batch-size", "4", "--device", "cpu"]) == 0
    assert main(["eval", "generate", "--model", str(tiny_assets["base"]), "--instructions", inst,
                 "--max-new-tokens", "6", "--out", str(tmp_path / "base"), "--name", "base"]) == 0

    # the reference: base-model outputs, except two rows that are the DPO run's own (identical -> draws)
    dpo = json.loads((runs["run_dpo"] / "eval" / "model_outputs.json").read_text())
    ref = json.loads((tmp_path / "base" / "model_outputs.json").read_text())
    for i in (0, 1):
        ref[i]["output"] = dpo[i]["output"]
    n_same = sum(a["output"] == b["output"] for a, b in zip(dpo, ref))
    (tmp_path / "reference.json").write_text(json.dumps(ref))

    judge = tiny_judge_config(tmp_path / "judge_cfg", tiny_assets["judge"])
    for name in runs:
        assert main(["eval", "alpaca", str(runs[name]), "--reference", str(tmp_path / "reference.json"),
                     "--judge", str(judge)]) == 0
    folder = runs["run_dpo"] / "eval" / "alpaca_eval" / "tiny_judge"
    s = json.loads((folder / "summary.json").read_text())
    ann = json.loads((folder / "annotations.json").read_text())
    assert len(ann) == s["n_total"] == s["n_instructions"] == 6 and s["n_failed"] == 0   # the join kept every row
    assert s["n_draws"] == n_same >= 2 and s["judge"]["weighted"] and s["run_dir"] == str(runs["run_dpo"])
    prefs = [a["preference"] for a in ann]
    assert prefs[0] == prefs[1] == 1.5
    assert all(1 < p < 2 and p != 1.5 for a, p in zip(ann, prefs) if a["output_1"] != a["output_2"])  # weighted
    assert s["win_rate"] == pytest.approx(100 * sum(p - 1 for p in prefs) / 6)
    assert "not the official 805" in s["length_controlled_reason"]

    capsys.readouterr()
    assert main(["eval", "report", str(runs["run_dpo"]), str(runs["run_simpo"]), "--out", str(tmp_path / "rep")]) == 0
    md = capsys.readouterr().out
    assert "| objective | gemma-7b, dpo-mix-7k |" in md and "| DPO |" in md and "| SimPO |" in md
    assert md.count("**") == 2   # one best win rate in the single column; no LC values to mark
    assert (tmp_path / "rep" / "table.csv").is_file() and offline == []


@pytest.mark.slow
def test_a_real_mpo_train_run_folder(tiny_assets, offline, tmp_path, capsys):
    """`mpo train` (llm/) on the tiny preference data, then `mpo eval generate --run` on its folder: the run
    folder contract for real; the trained run names colours, so a judge preferring colours favours it."""
    pytest.importorskip("trl")
    import yaml

    import tiny_lm
    import test_eval_support as sup

    data = tmp_path / "prefs.jsonl"
    data.write_text("".join(json.dumps(r) + "\n" for r in tiny_lm.preference_rows(64, seed=1, conversational=True)))
    run = tmp_path / "runs" / "tiny-ta-mpo"
    recipe = {"kind": "llm", "name": "tiny-ta-mpo", "model": {"name_or_path": str(tiny_assets["base"]), "dtype": "float32"},
              "tokenizer": {"chat_template": "model"}, "peft": {"r": 8, "lora_alpha": 16, "lora_dropout": 0.0},
              "data": {"train": [{"name": str(data), "split": "train"}]},
              "objective": {"name": "ta_mpo", "params": {"beta": 2.0, "schedule": "linear", "length_normalize": True}},
              "stages": [{"name": "po", "kind": "po", "epochs": 4, "learning_rate": 3e-3}],
              "training": {"per_device_train_batch_size": 8, "gradient_accumulation_steps": 1, "max_length": 64,
                           "gradient_checkpointing": False, "precision": "fp32", "lr_scheduler_type": "constant",
                           "warmup_ratio": 0.0, "logging_steps": 5, "save_steps": 100, "use_cpu": True},
              "output_dir": str(run), "seed": 0}
    (tmp_path / "r.yaml").write_text(yaml.safe_dump(recipe))
    assert main(["train", str(tmp_path / "r.yaml")]) == 0
    inst = str(tiny_assets["instructions"])
    assert main(["eval", "generate", "--run", str(run), "--instructions", inst, "--max-new-tokens", "6"]) == 0
    assert main(["eval", "generate", "--model", str(tiny_assets["base"]), "--instructions", inst,
                 "--max-new-tokens", "6", "--out", str(tmp_path / "base"), "--name", "base"]) == 0
    outs = json.loads((run / "eval" / "model_outputs.json").read_text())
    assert {r["generator"] for r in outs} == {"tiny-ta-mpo"}
    assert sum(r["output"].split()[:3] == ["my", "answer", "is"] for r in outs) >= 4   # it learned something
    judge = sup.scripted_judge_config(tmp_path / "cfg", "test_eval_support:prefer_colour", name="colour")
    assert main(["eval", "alpaca", str(run), "--reference", str(tmp_path / "base" / "model_outputs.json"),
                 "--judge", str(judge)]) == 0
    s = json.loads((run / "eval" / "alpaca_eval" / "colour" / "summary.json").read_text())
    assert s["win_rate"] > 75 and s["run_dir"] == str(run)
    capsys.readouterr()
    assert main(["eval", "report", str(run), "--out", str(tmp_path / "rep")]) == 0
    assert "| TA-MPO (1) |" in capsys.readouterr().out      # labels from the run's resolved_recipe.yaml
