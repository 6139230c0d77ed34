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
