"""mpo eval report: judged runs in the layout of Table 2 (rows objectives, columns base model + dataset)."""

import csv
import io
import json

import pytest

from eval.report import run_labels, write_report
from mpo.cli import main
from mpo.errors import ConfigError, InputError

JUDGE = {"name": "vllm_llama31_70b", "model": "meta-llama/Llama-3.1-70B-Instruct", "weighted": True}


def _run(root, name, objective, model, dataset, wr, se, lc=None, lcse=None, judge=JUDGE, reason=None, recipe=True):
    run = root / name
    folder = run / "eval" / "alpaca_eval" / judge["name"]
    folder.mkdir(parents=True)
    info = {"model": {"name_or_path": model, "revision": None, "trust_remote_code": False, "dtype": "bfloat16"},
            "tokenizer": {"name_or_path": model, "chat_template": None}}
    if recipe:  # what mpo train records: the stages, their objectives, the training datasets
        info.update({"stages": [{"name": "sft", "kind": "sft"}, {"name": "po", "kind": "po"}],
                     "objectives": {"sft": {"name": "sft", "params": {}}, "po": {"name": objective, "params": {}}},
                     "datasets": [dataset]})
    (run / "run.json").write_text(json.dumps(info))
    (folder / "summary.json").write_text(json.dumps({
        "complete": True, "generator": name, "win_rate": wr, "standard_error": se, "n_total": 805, "n_draws": 3,
        "length_controlled_winrate": lc, "lc_standard_error": lcse,
        "length_controlled_reason": reason if lc is None else None, "judge": judge,
        "reference": {"sha256": "abc", "path": "official"}, "labels": {}, "run_dir": None}))
    return str(run)


@pytest.fixture
def table2(tmp_path):
    """Six runs of Table 2's first two columns (values from the thesis)."""
    g, m, dm, cap = "google/gemma-7b", "mistralai/Mistral-7B-v0.1", "argilla/dpo-mix-7k", \
        "argilla/distilabel-capybara-dpo-7k-binarized"
    return [
        _run(tmp_path, "cpo_g_dm", "cpo", g, dm, 28.9, 1.6, 21.9, 0.2),
        _run(tmp_path, "dpo_g_dm", "dpo", g, dm, 30.7, 1.6, 31.0, 0.3),
        _run(tmp_path, "ta_g_dm", "ta_mpo", g, dm, 35.4, 1.7, 29.1, 0.1),
        _run(tmp_path, "cpo_m_dm", "cpo", m, dm, 31.0, 1.6, 21.7, 0.3),
        _run(tmp_path, "dpo_m_dm", "dpo", m, dm, 32.8, 1.6, None, None, reason="df_gamed.csv is not available"),
        _run(tmp_path, "ta_m_dm", "ta_mpo", m, dm, 41.6, 1.7, 30.6, 0.2),
        _run(tmp_path, "dpo_g_cap", "dpo", g, cap, 37.9, 1.7, 32.8, 0.2),
    ]


def test_table2_layout_and_best_per_column(table2, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["eval", "report", *table2, "--out", str(out)]) == 0
    md = (out / "table.md").read_text()
    assert capsys.readouterr().out.startswith(md)
    lines = md.splitlines()
    assert lines[0] == ("| objective | gemma-7b, dpo-mix-7k | Mistral-7B-v0.1, dpo-mix-7k | "
                        "gemma-7b, distilabel-capybara-dpo-7k-binarized |")
    rows = {ln.split(" | ")[0].strip("| "): ln for ln in lines[2:5]}
    assert list(rows) == ["CPO", "DPO", "TA-MPO"]
    assert "| 28.9±1.6 (21.9±0.2) |" in rows["CPO"]
    assert "**35.4±1.7** (29.1±0.1)" in rows["TA-MPO"] and "30.7±1.6 (**31.0±0.3**)" in rows["DPO"]  # bold apart
    assert "32.8±1.6 (n/a[^1])" in rows["DPO"] and "**41.6±1.7** (**30.6±0.2**)" in rows["TA-MPO"]
    assert rows["CPO"].rstrip().endswith("| - |")               # CPO has no capybara run
    assert "[^1]: length-controlled win rate not reported: df_gamed.csv is not available" in md
    assert "Judge: vllm_llama31_70b (meta-llama/Llama-3.1-70B-Instruct)" in md
    wide = list(csv.reader(io.StringIO((out / "table.csv").read_text())))
    assert wide[0][0] == "objective" and wide[3][1] == "35.4±1.7* (29.1±0.1)" and wide[2][2] == "32.8±1.6 (n/a)"
    long = list(csv.DictReader(io.StringIO((out / "runs.csv").read_text())))
    assert len(long) == 7 and {r["objective"] for r in long} == {"CPO", "DPO", "TA-MPO"}
    best = [(r["objective"], r["model"]) for r in long if r["best_win_rate"] == "True"]
    assert sorted(best) == [("DPO", "gemma-7b"), ("TA-MPO", "Mistral-7B-v0.1"), ("TA-MPO", "gemma-7b")]
    rep = json.loads((out / "report.json").read_text())
    assert rep["runs"][0]["label_sources"]["objective"].endswith("run.json")


def test_explicit_labels_and_missing_ones(tmp_path):
    a = _run(tmp_path, "a", "ta_mpo", "google/gemma-7b", "argilla/dpo-mix-7k", 31.5, 1.6, recipe=True)
    b = _run(tmp_path, "b", "ta_mpo", "google/gemma-7b", "argilla/dpo-mix-7k", 35.4, 1.7, recipe=True)
    with pytest.raises(InputError, match="both are TA-MPO on gemma-7b, dpo-mix-7k.*--label"):
        write_report([a, b], tmp_path / "r")
    res = write_report([a, b], tmp_path / "r", label_args=[f"{a}:objective=TA-MPO (1)", f"{b}:objective=TA-MPO (3)"])
    assert "| TA-MPO (1) | 31.5±1.6 (n/a[^1]) |" in res["markdown"] and "**35.4±1.7**" in res["markdown"]
    c = _run(tmp_path, "c", "x", "google/gemma-7b", "d", 30.0, 1.0, recipe=False)  # run.json only: no objective
    with pytest.raises(InputError, match=r"no objective, dataset label found.*--label .*c:objective=\.\.\."):
        write_report([c], tmp_path / "r2")
    res = write_report([c], tmp_path / "r2", label_args=[f"{c}:objective=SFT", f"{c}:dataset=dpo-mix-7k"])
    assert res["table"]["columns"] == [("gemma-7b", "dpo-mix-7k")]
    with pytest.raises(ConfigError, match="unknown key 'objectiv'.*Did you mean 'objective'"):
        write_report([c], tmp_path / "r3", label_args=[f"{c}:objectiv=SFT"])


def test_mixed_judges_are_refused(tmp_path):
    a = _run(tmp_path, "a", "dpo", "m", "d", 30.0, 1.0)
    b = _run(tmp_path, "b", "cpo", "m", "d", 31.0, 1.0, judge={"name": "local_hf", "model": "x", "weighted": True})
    with pytest.raises(InputError, match="different judges"):
        write_report([a, b], tmp_path / "r")
    assert write_report([a, b], tmp_path / "r", allow_mixed=True)["table"]["rows"] == ["DPO", "CPO"]
    (tmp_path / "a" / "eval" / "alpaca_eval" / "local_hf").mkdir()
    (tmp_path / "a" / "eval" / "alpaca_eval" / "local_hf" / "summary.json").write_text(
        (tmp_path / "b" / "eval" / "alpaca_eval" / "local_hf" / "summary.json").read_text())
    with pytest.raises(InputError, match="several judges.*--judge NAME"):
        write_report([a, b], tmp_path / "r")
    assert write_report([a, b], tmp_path / "r", judge="local_hf")["table"]["rows"] == ["DPO", "CPO"]


def test_unjudged_run_says_what_to_do(tmp_path, capsys):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run.json").write_text("{}")
    assert main(["eval", "report", str(tmp_path / "run"), "--out", str(tmp_path / "r")]) == 2
    assert "run `mpo eval alpaca" in capsys.readouterr().err


def test_run_labels_read_what_mpo_train_records():
    from eval.report import display_objective

    info = {"model": {"name_or_path": "google/gemma-7b"},
            "stages": [{"name": "sft", "kind": "sft"}, {"name": "po", "kind": "po"}],
            "objectives": {"sft": {"name": "sft", "params": {}},
                           "po": {"name": "ta_mpo", "params": {"beta": 0.05, "schedule": "quadratic"}}},
            "datasets": ["argilla/dpo-mix-7k", "HuggingFaceH4/ultrafeedback"]}
    lab = run_labels(info)
    assert lab == {"objective": "ta_mpo", "objective_schedule": "quadratic", "model": "google/gemma-7b",
                   "dataset": "dpo-mix-7k+ultrafeedback"}
    assert display_objective(lab["objective"], lab["objective_schedule"]) == "TA-MPO (2)"
    assert display_objective("simpo") == "SimPO" and display_objective("ta_mpo", "cosine") == "TA-MPO (cosine)"
    # labels the run recorded win; an SFT-only run is labelled by its SFT stage
    assert run_labels({**info, "labels": {"objective": "TA-MPO (mine)"}})["objective"] == "TA-MPO (mine)"
    sft_only = {"stages": [{"name": "sft", "kind": "sft"}], "objectives": {"sft": {"name": "sft", "params": {}}}}
    assert run_labels(sft_only) == {"objective": "sft"}
