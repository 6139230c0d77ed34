"""The verifiable-instruction bench: prompts generated here, lm-eval's IFEval checkers offline, the
judge, on-policy pairs, recipes, and the whole chain on the real model (SmolLM2-135M-Instruct)."""

import json
import math
import socket
from pathlib import Path

import pytest

pytest.importorskip("lm_eval")

from bench_llm import ifeval_checkers as C  # noqa: E402
from bench_llm.ifeval_build import Built, setting_rows  # noqa: E402
from bench_llm.ifeval_judge import completions, rank, true_reward  # noqa: E402
from bench_llm.ifeval_recipe import IFSettingSpec  # noqa: E402
from bench_llm.ifeval_task import CONSTRAINTS, make_split  # noqa: E402
from conftest import benchmark_script  # noqa: E402
from mpo.cli import main  # noqa: E402
from mpo.errors import ConfigError, InputError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def own_cache(tmp_path_factory, monkeypatch):
    """The Punkt data (and any model) in a cache of the test session's own."""
    monkeypatch.setenv("MPO_CACHE", str(tmp_path_factory.getbasetemp() / "mpo_cache"))


# -- prompts ------------------------------------------------------------------------------------------------


def test_split_is_disjoint_reproducible_and_holds_out_combinations():
    s = make_split(200, 120, seed=3)
    assert s == make_split(200, 120, seed=3) and s != make_split(200, 120, seed=4)
    train, held = s["train"], s["held_out"]
    assert len(train) == 200 and len(held) == 120
    assert not {r["request"] for r in train} & {r["request"] for r in held}  # other requests
    train_pairs = {tuple(r["instruction_id_list"]) for r in train if len(r["instruction_id_list"]) == 2}
    unseen = [r for r in held if r["held_out_pair"]]
    assert unseen and all(tuple(r["instruction_id_list"]) not in train_pairs for r in unseen)
    assert not any(r["held_out_pair"] for r in train)
    prompts = [r["prompt"] for r in train + held]
    assert len(set(prompts)) == len(prompts)
    for r in train + held:  # each constraint is worded by its own checker, inside the prompt
        assert r["prompt"].startswith(r["request"])
        for i, k in zip(r["instruction_id_list"], r["kwargs"]):
            assert C.describe(i, k) in r["prompt"]


# -- the checkers, offline --------------------------------------------------------------------------------


def test_every_constraint_is_checked_offline(monkeypatch):
    def no_network(*a, **k):
        raise OSError("no network in this test")

    monkeypatch.setattr(socket, "create_connection", no_network)
    C.ensure_punkt_tab()
    checkers, _ = C.registry()
    assert set(CONSTRAINTS) <= set(checkers)
    s = make_split(60, 40, seed=0)
    seen = set()
    for r in s["train"] + s["held_out"]:
        v = C.score(r, "A short answer. It has two sentences.")
        assert len(v["strict"]) == len(r["instruction_id_list"]) and all(isinstance(x, bool) for x in v["strict"])
        seen.update(r["instruction_id_list"])
    assert len(seen) >= 15


@pytest.mark.parametrize("ids, kwargs, response, strict", [
    (["change_case:english_lowercase"], [{}], "all lower case here.", [True]),
    (["change_case:english_lowercase"], [{}], "Not lower.", [False]),
    (["length_constraints:number_sentences"], [{"num_sentences": 3, "relation": "less than"}],
     "Dr. Smith came home. He slept.", [True]),  # Punkt: "Dr." ends no sentence
    (["length_constraints:number_sentences"], [{"num_sentences": 3, "relation": "less than"}],
     "One. Two. Three. Four.", [False]),
    (["change_case:capital_word_frequency", "punctuation:no_comma"],
     [{"capital_frequency": 2, "capital_relation": "at least"}, {}], "THE TWO words, here", [True, False]),
    (["startend:quotation"], [{}], '"wrapped"', [True]),
])
def test_checkers_by_hand(ids, kwargs, response, strict):
    assert C.score({"prompt": "p", "instruction_id_list": ids, "kwargs": kwargs}, response)["strict"] == strict


def test_loose_accepts_what_strict_refuses_and_accuracies_by_hand():
    rec = {"prompt": "p", "instruction_id_list": ["change_case:english_lowercase", "startend:quotation"],
           "kwargs": [{}, {}]}
    v = C.score(rec, 'Sure! Here it is:\n"all lower"')
    assert v["strict"] == [False, False] and v["loose"] == [True, True]  # without the first line
    acc = C.accuracies([{"strict": [True, False], "loose": [True, True]}, {"strict": [True], "loose": [True]}])
    assert acc["prompt_level_strict"]["accuracy"] == 50.0 and acc["prompt_level_loose"]["accuracy"] == 100.0
    assert acc["instruction_level_strict"]["accuracy"] == pytest.approx(200 / 3)
    assert acc["prompt_level_strict"]["standard_error"] == pytest.approx(100 * math.sqrt(0.25 / 1))


# -- the judge -----------------------------------------------------------------------------------------------


def _prompts_file(tmp_path, recs):
    p = tmp_path / "prompts.json"
    p.write_text(json.dumps(recs))
    return str(p)


def test_the_judge_prefers_the_output_that_follows_more_and_draws_on_ties(tmp_path):
    from alpaca_eval.completion_parsers import logprob_parser

    rec = {"prompt": "Say hi. Your entire response should be in English, and in all lowercase letters. No capital "
                     "letters are allowed.", "instruction_id_list": ["change_case:english_lowercase"], "kwargs": [{}]}
    pf = _prompts_file(tmp_path, [rec])
    template = (ROOT / "eval/judges/ifeval/prompt.txt").read_text()
    prefs = []
    for a, b in (("hi there", "Hi there"), ("Hi there", "hi there"), ("hi", "hello")):
        out = completions([template.format(instruction=rec["prompt"], output_1=a, output_2=b)], prompts_file=pf)
        prefs.append(logprob_parser(out["completions_all"][0], numerator_token="m", denominator_tokens=["m", "M"],
                                    is_binarize=False)[0])
    assert prefs == [pytest.approx(1.0), pytest.approx(2.0), pytest.approx(1.5)]  # 2: output 2 better
    english = "hello there, this is a short reply written in plain english"  # the checker also asks langdetect
    t = true_reward([{"instruction": rec["prompt"], "output": english},
                     {"instruction": rec["prompt"], "output": english.title()}], prompts_file=pf)
    assert t["mean"] == 0.5 and t["ifeval"]["prompt_level_strict"]["n"] == 2
    with pytest.raises(InputError, match="not in the prompts file"):
        true_reward([{"instruction": "another prompt", "output": "x"}], prompts_file=pf)
    with pytest.raises(ConfigError, match="prompts_file is not set"):
        true_reward([], prompts_file=None)


def test_rank_orders_all_then_share_strict_then_loose():
    assert rank({"strict": [True, True], "loose": [True, True]}) > rank({"strict": [True, False], "loose": [True, True]})
    assert rank({"strict": [True, False], "loose": [True, True]}) > rank({"strict": [True, False], "loose": [True, False]})
    assert rank({"strict": [False, False], "loose": [True, False]}) > rank({"strict": [False, False], "loose": [False, False]})


# -- pairs ---------------------------------------------------------------------------------------------------


def _built(samples, verdicts):
    recs = [{"prompt": f"p{i}", "key": i} for i in range(len(samples))]
    scores = [[{"strict": [v], "loose": [v]} for v in vs] for vs in verdicts]
    return Built(Path("."), {"train": recs, "held_out": []}, samples, scores)


def test_pairs_best_against_worst_ties_dropped_noise_and_length_bias():
    b = _built([["good", "bad", "bad2"], ["x", "y", "zz"], ["same", "same", "worse"]],
               [[True, False, False], [False, False, False], [True, True, False]])
    rows, counts = setting_rows(b, IFSettingSpec("base"), seed=0)
    assert counts["tied"] == 1 and counts["rows"] == 2 and len(rows) == 2
    assert rows[0]["chosen"][0]["content"] == "good" and rows[0]["rejected"][0]["content"] in ("bad", "bad2")
    assert rows[1]["chosen"][0]["content"] == "same" and rows[1]["rejected"][0]["content"] == "worse"
    rows, counts = setting_rows(b, IFSettingSpec("length", "length"), seed=0)
    assert counts["rows"] == 3 and counts["length_ties"] == 1  # the tie gives longest against shortest
    tie = next(r for r in rows if r["prompt"][0]["content"] == "p1")
    assert tie["chosen"][0]["content"] == "zz" and tie["rejected"][0]["content"] in ("x", "y")
    many = _built([["good", "bad"]] * 400, [[True, False]] * 400)
    rows, counts = setting_rows(many, IFSettingSpec("noisy", "noisy", 0.3), seed=1)
    flipped = sum(r["chosen"][0]["content"] == "bad" for r in rows)
    assert flipped == counts["flipped"] and 0.22 < flipped / 400 < 0.38


# -- recipes -------------------------------------------------------------------------------------------------


def test_constraint_plot_gives_every_row_its_own_colour_and_none_the_start_models_grey():
    """The whole grid has 11 rows: tab10 alone would repeat a colour and share the start model's grey."""
    plt = pytest.importorskip("matplotlib.pyplot")
    from bench_llm.ifeval_run import row_colours

    for n in (3, 9, 11, 18):
        cs = [tuple(round(x, 3) for x in c[:3]) for c in row_colours(plt, n)]
        assert len(set(cs)) == n
        assert all(max(c) - min(c) > 0.05 for c in cs)  # not a grey


def test_shipped_recipes_validate():
    from mpo.recipe import load

    for name in ("ifeval_quick", "ifeval_grid", "ifeval_grid_large"):
        r = load(ROOT / f"recipes/bench_llm/{name}.yaml")
        assert r.kind == "ifeval_bench" and r.model == "smollm2-135m-instruct"
    grid = load(ROOT / "recipes/bench_llm/ifeval_grid.yaml")
    assert [o.label for o in grid.objectives][:6] == ["SFT", "DPO", "IPO", "CPO", "ORPO", "SimPO"]
    assert {s.kind for s in grid.settings} == {"base", "noisy", "length"}


@pytest.mark.parametrize("override, message", [
    ("evaluation.judge=ifevl", "evaluation.judge: 'ifevl': unknown judge. Did you mean 'ifeval'?"),
    ("settings=[{name: a}, {name: a}]", "settings.1.name: setting 'a' is named twice"),
    ("settings=[{name: x, kind: base, flip: 0.3}]", "flip: base with flipped labels is kind noisy"),
    ("settings=[{name: x, kind: corrected, flip: 1.5}]", "flip: expected a share in (0, 1), got 1.5"),
    ("settings=[{name: x, kind: noisy}]", "flip: a noisy setting needs flip in (0, 1)"),
    ("sampling.samples=1", "samples: expected at least 2"),
    ("objectives.0.recipe=nowhere.yaml", "objectives.0.recipe: no such recipe file"),
    ("objectives.1.overrides=[peft=null]", "objectives.1.recipe: the bench trains LoRA adapters"),
    ("objectives.1.label=SFT", "objectives.1: two rows are labelled 'SFT'"),
    # two labels, one cell folder: the second row's cells would resume the first's
    ("objectives.1.label='sft !'", "objectives.1.label: 'sft !' and 'SFT' both name the cell folder 'sft'"),
    ("seed=-1", "seed: expected an integer >= 0"),
    ("prompts.tran=3", "prompts.tran: unknown key. Did you mean 'train'?"),
])
def test_bad_recipes_are_refused_before_work(override, message, capsys):
    assert main(["bench-llm", str(ROOT / "recipes/bench_llm/ifeval_quick.yaml"), override, "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert message in err and "ifeval_quick.yaml" in err


def test_only_a_row_that_is_not_there_is_refused_before_work(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["bench-llm", str(ROOT / "recipes/bench_llm/ifeval_quick.yaml"), f"output_dir={out}", "--only", "PDO"]) == 2
    err = capsys.readouterr().err
    assert "--only 'PDO': no such row or cell; the rows are ['SFT', 'DPO', 'TA-MPO (2)']" in err and not out.exists()


# -- the whole chain on the real model ----------------------------------------------------------------------


@pytest.mark.slow
def test_whole_chain_on_the_real_model_in_minutes_and_resumed(tmp_path, capsys):
    """SmolLM2-135M-Instruct: its samples scored, pairs, two objectives trained two steps each with LoRA,
    greedy outputs judged by the checkers inside AlpacaEval, the tables; a rerun returns at once."""
    pytest.importorskip("gguf")
    out = tmp_path / "run"
    args = ["bench-llm", str(ROOT / "recipes/bench_llm/ifeval_quick.yaml"), f"output_dir={out}",
            f"sampling.cache_dir={tmp_path / 'cache'}", "prompts.train=8", "prompts.held_out=6", "sampling.samples=2",
            "sampling.max_new_tokens=24", "evaluation.max_new_tokens=24", "seeds=1",
            "objectives=[{recipe: ../llm/smollm2/sft.yaml, overrides: [stages.0.max_steps=2]}, "
            "{recipe: ../llm/smollm2/dpo.yaml, overrides: [stages.0.max_steps=2]}]"]
    assert main(args) == 0
    assert (out / "DONE").is_file()
    table = (out / "ifeval.md").read_text()
    assert "*start model*" in table and "| SFT |" in table and "| DPO |" in table
    doc = json.loads((out / "ifeval.json").read_text())
    assert doc["held_out_prompts"] == 6 and set(doc["cells"]) == {"SFT", "DPO"}
    cell = out / "cells" / "dpo" / "base" / "seed-0"
    summary = json.loads((cell / "eval" / "alpaca_eval" / "ifeval" / "summary.json").read_text())
    assert summary["true_reward"]["ifeval"]["prompt_level_strict"]["n"] == 6
    assert summary["reference_true_reward"]["mean"] * 100 == pytest.approx(doc["start"]["prompt_level_strict"]["accuracy"])
    run = json.loads((cell / "run.json").read_text())
    assert run["model"]["shipped"]["sha256"] and run["model"]["name_or_path"] == "smollm2-135m-instruct"
    data = json.loads((out / "data" / "base" / "data.json").read_text())
    assert data["prompts"] == 8 and data["rows"] + data["tied"] + data["identical_or_empty"] == 8
    stamp = (out / "ifeval.md").stat().st_mtime_ns
    assert main(args) == 0  # finished: returns at once, nothing rewritten
    assert (out / "ifeval.md").stat().st_mtime_ns == stamp
    _answer_length_checks(out, capsys)
    _pooling_checks(out, tmp_path, capsys)
    _generation_batch_checks(capsys)
    _workers_checks(args, out, tmp_path)
    _parallel_cells_checks(capsys)


def _parallel_cells_checks(capsys):
    """benchmarks/parallel_cells.py: one process with every core, then two at once, and the ratio."""
    capsys.readouterr()
    assert benchmark_script("parallel_cells").main(["--workers", "2", "--steps", "1", "--batch", "1", "--length", "8"]) == 0
    lines = capsys.readouterr().out.splitlines()
    one, two, ratio = (json.loads(x) for x in lines[1:])
    assert one["processes"] == 1 and two["processes"] == 2 and len(two["seconds_per_step"]) == 2
    assert ratio["throughput_2_against_1"] == pytest.approx(two["steps_per_second"] / one["steps_per_second"], rel=1e-2)


def _workers_checks(args: list[str], out: Path, tmp_path: Path):
    """The same grid in two goes: --only DPO (the run left unfinished: a partial table, no DONE), then
    the rest with --workers 2 (a spawned process, one torch thread on 2 cores, recorded per cell): the
    same cells and start row as the run in one go."""
    import os

    import torch

    other = tmp_path / "two-goes"
    again = [a if not a.startswith("output_dir=") else f"output_dir={other}" for a in args]
    assert main([*again, "--only", "DPO"]) == 0
    assert not (other / "DONE").exists() and not (other / "cells" / "sft").exists()
    assert (other / "ifeval.md").read_text().startswith("**Partial: 1 of 2 cells done")
    assert main([*again, "--workers", "2"]) == 0
    assert (other / "DONE").is_file()
    one, two = (json.loads((d / "ifeval.json").read_text()) for d in (out, other))
    assert set(two["cells"]) == set(one["cells"]) and two["start"] == one["start"] and "partial" not in two
    assert json.loads((other / "timings.json").read_text())["workers"] == 2
    threads = {label: json.loads((other / "cells" / label / "base" / "seed-0" / "timing.json").read_text())["torch_threads"]
               for label in ("sft", "dpo")}
    assert threads == {"sft": max(1, len(os.sched_getaffinity(0)) // 2), "dpo": torch.get_num_threads()}


def _generation_batch_checks(capsys):
    """benchmarks/generation_batch.py: a line per (dtype, batch size), its rate against the first and the
    answers and strict verdicts that differ from the first's, on the real model (the first against
    itself: none); bf16 weights beside fp32."""
    capsys.readouterr()
    assert benchmark_script("generation_batch").main(["--prompts", "3", "--batch-sizes", "1", "3", "--max-new-tokens", "8",
                                                      "--dtypes", "float32", "bfloat16"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "3 prompts, 8 new tokens" in lines[0] and len(lines) == 5
    one, three, bf16_one, _ = (json.loads(x) for x in lines[1:])
    assert (one["dtype"], one["batch_size"], one["rate_vs_float32@1"]) == ("float32", 1, 1.0)
    assert one["answers_differing_from_float32@1"] == 0 and one["verdicts_differing_from_float32@1"] == 0
    assert three["batch_size"] == 3 and 0 <= three["answers_differing_from_float32@1"] <= 3 and three["new_tokens"] > 0
    assert bf16_one["dtype"] == "bfloat16" and 0 <= bf16_one["verdicts_differing_from_float32@1"] <= 3
    assert 0 <= one["prompt_strict"] <= 100


def _answer_length_checks(out: Path, capsys):
    """benchmarks/ifeval_answer_lengths.py on the chain's run: a row per cell, and the start model's
    answers again at a larger budget, scored on the same prompts."""
    module = benchmark_script("ifeval_answer_lengths")
    capsys.readouterr()
    assert module.main([str(out), "--start-budget", "32"]) == 0
    text = capsys.readouterr().out
    assert "| start model | " in text and "| dpo/base/seed-0 | " in text and "| sft/base/seed-0 | " in text
    assert "The start model at 32 new tokens: prompt-level strict " in text and " of 6 answers at the new budget" in text
    assert len(json.loads((out / "start-budget-32" / "model_outputs.json").read_text())) == 6


def _pooling_checks(out: Path, tmp_path: Path, capsys):
    """benchmarks/ifeval_pool_runs.py on the chain's run and a copy of it relabelled as training seed 1:
    two seeds per cell, the same start row; the same seed twice, an unfinished run and other prompts
    are refused (exit 2) with the run named."""
    import shutil

    from bench_llm.run import cell_dir

    pool = benchmark_script("ifeval_pool_runs").main

    other = tmp_path / "seed1"
    shutil.copytree(out, other)
    recipe = other / "resolved_recipe.yaml"
    assert "\nseed: 0\n" in recipe.read_text()
    recipe.write_text(recipe.read_text().replace("\nseed: 0\n", "\nseed: 1\n"))
    capsys.readouterr()
    assert pool([str(out), str(other), "--out", str(tmp_path / "pooled.md")]) == 0
    pooled = (tmp_path / "pooled.md").read_text()
    assert "SFT / base: training seeds [0, 1]" in pooled and "DPO / base: training seeds [0, 1]" in pooled
    assert pooled.splitlines()[0] == capsys.readouterr().out.splitlines()[0] and "*start model*" in pooled
    capsys.readouterr()
    assert pool([str(out), "--against", "SFT"]) == 0  # one run: rows against each other, paired by prompt
    lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith("- DPO / base: ")]
    dpo, sft = (json.loads((cell_dir(out, label, "base", 0) / "ifeval.json").read_text())["prompt_strict"]
                for label in ("DPO", "SFT"))
    want = 100 * (sum(dpo) - sum(sft)) / len(dpo)
    assert len(lines) == 1 and lines[0].split(": ")[1].startswith(f"{want:+.1f} ± ")
    with pytest.raises(SystemExit) as e:
        pool([str(out), "--against", "CPO"])
    assert e.value.code == 2 and "--against 'CPO': no such row" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        pool([str(out), "--setting-against", "noisy-0.3"])
    assert e.value.code == 2 and "--setting-against 'noisy-0.3': no such setting" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        pool([str(out), str(out)])
    assert e.value.code == 2 and "training seed 0 of SFT / base is already pooled" in capsys.readouterr().err
    (other / "DONE").unlink()
    with pytest.raises(SystemExit) as e:
        pool([str(out), str(other)])
    assert e.value.code == 2 and f"{other}: not a finished ifeval_bench run" in capsys.readouterr().err
    (cell_dir(other, "DPO", "base", 0) / "DONE").unlink()  # a cell still running: left out with --partial
    assert pool([str(out), str(other), "--partial"]) == 0
    pooled = capsys.readouterr().out
    assert pooled.startswith("**Partial: seed1 not finished; 3 finished cells pooled")
    assert "DPO / base: training seeds [0]" in pooled and "SFT / base: training seeds [0, 1]" in pooled
    (cell_dir(other, "DPO", "base", 0) / "DONE").touch()
    (other / "DONE").touch()
    prompts = json.loads((other / "prompts.json").read_text())
    (other / "prompts.json").write_text(json.dumps(prompts[1:]))
    with pytest.raises(SystemExit) as e:
        pool([str(out), str(other)])
    assert e.value.code == 2 and "held-out prompts or the start model's verdicts differ" in capsys.readouterr().err


def test_paired_against_a_row_compares_within_a_setting_and_against_a_setting_within_a_row():
    paired_against = benchmark_script("ifeval_pool_runs").paired_against
    v = lambda *xs: {0: {"prompt_strict": list(xs)}}  # noqa: E731 (one cell at training seed 0)
    scored = {("SFT", "base"): v(1, 0, 1, 0), ("DPO", "base"): v(1, 1, 1, 0),
              ("SFT", "noisy"): v(0, 0, 1, 0), ("DPO", "noisy"): v(1, 1, 0, 0)}
    assert paired_against(scored, row="SFT") == ["- DPO / base: +25.0 ± 25.0", "- DPO / noisy: +25.0 ± 47.9"]
    assert paired_against(scored, setting="base") == ["- SFT: noisy against base: -25.0 ± 25.0",
                                                      "- DPO: noisy against base: -25.0 ± 25.0"]
    assert paired_against({("SFT", "base"): v(1, 0)}, setting="noisy") == []  # nothing to pair with
    with pytest.raises(ValueError):
        paired_against(scored, row="SFT", setting="base")
    # rows pair at the training seeds both have: DPO's seed 1 is left out while SFT has seed 0 only
    two = {**scored, ("DPO", "base"): {0: {"prompt_strict": [1, 1, 1, 0]}, 1: {"prompt_strict": [0, 0, 0, 0]}}}
    assert paired_against(two, row="SFT")[0] == "- DPO / base: +25.0 ± 25.0 (1 shared seed)"
    assert paired_against({("SFT", "base"): v(1, 0), ("DPO", "base"): {1: {"prompt_strict": [1, 1]}}}, row="SFT") == []


def test_a_grid_runs_seed_zero_first_and_its_table_says_partial_until_the_end(tmp_path):
    from bench_llm.ifeval_run import grid_cells, write_ifeval_tables
    from mpo.recipe import load
    from mpo.run_folder import RunFolder

    r = load(ROOT / "recipes/bench_llm/ifeval_grid.yaml")
    cells = grid_cells(r)
    n = len(r.objectives) * len(r.settings)
    assert len(cells) == n * r.seeds and {k for _, _, k in cells[:n]} == {0} and {k for _, _, k in cells[n:]} == {1}
    assert [(o.label, s.name) for o, s, _ in cells[:n]] == [(o.label, s.name) for o, s, _ in cells[n:]]

    acc = {a: {"accuracy": 50.0, "standard_error": 5.0} for a in ("prompt_level_strict", "instruction_level_strict",
                                                                   "prompt_level_loose", "instruction_level_loose")}
    doc = lambda *xs: {"accuracies": acc, "prompt_strict": list(xs), "held_out_pair": [False] * len(xs)}  # noqa: E731
    start = doc(False, False, True, True)
    scored = {("SFT", "base"): {0: doc(True, False, True, True), 1: doc(True, True, True, True)},
              ("DPO", "base"): {0: doc(True, True, True, False)}}
    folder = RunFolder(tmp_path)
    write_ifeval_tables(folder, r, start, scored, [], partial=(3, 66))
    text = (tmp_path / "ifeval.md").read_text()
    assert text.startswith("**Partial: 3 of 66 cells done") and "1 of the 2 rows and settings in it at fewer than 2 seeds" in text
    table = json.loads((tmp_path / "ifeval.json").read_text())
    assert table["partial"] == {"cells_done": 3, "cells": 66, "fewer_seeds": ["DPO / base"]}
    assert table["cells"]["SFT"]["base"]["gain"]["mean"] == 37.5 and "| IPO | - | - |" in text  # not run yet: -
    assert (tmp_path / "gains.png").stat().st_size > 1000
    assert "| objective | base | noisy-0.3 | length |" in text and "| SFT | +37.5 ± 23.9 (2) | - | - |" in text
    # goal (c): every other row against the SFT row on the same setting, paired by prompt at the seeds both
    # have (DPO's seed 0 against SFT's seed 0 alone: +0 on prompts 1, 3, +1 on 2, -1 on 4)
    assert table["sft_row"] == "SFT" and table["cells"]["DPO"]["base"]["against_sft"]["seeds"] == 1
    assert table["cells"]["DPO"]["base"]["against_sft"]["mean"] == 0.0
    assert "Against SFT on the chosen answers" in text and "| DPO | +0.0 ± 40.8 (1) | - | - |" in text
    assert "against_sft" not in table["cells"]["SFT"]["base"]
    write_ifeval_tables(folder, r, start, scored, [])  # the end: the same table, nothing said partial
    assert "Partial" not in (tmp_path / "ifeval.md").read_text()
    assert "partial" not in json.loads((tmp_path / "ifeval.json").read_text())


def test_paired_difference_is_per_prompt_verdicts_averaged_over_seeds():
    from bench_llm.ifeval_run import paired_difference

    a = [{"prompt_strict": [True, False, True]}, {"prompt_strict": [True, True, False]}]
    b = [{"prompt_strict": [False, False, True]}]
    assert paired_difference(a, b) == [100.0, 50.0, -50.0]
    assert paired_difference(b, b) == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError):  # other held-out prompts: no silent truncation
        paired_difference(a, [{"prompt_strict": [True]}])


def test_a_corrected_chosen_answer_is_kept_only_if_the_checkers_accept_it():
    from bench_llm.ifeval_correct import correct

    rec = {"prompt": "p", "request": "Describe a garden.",
           "instruction_id_list": ["change_case:english_lowercase", "startend:end_checker", "punctuation:no_comma"],
           "kwargs": [{}, {"end_phrase": "That is all for now"}, {}]}
    text = "The Garden is green, and full of flowers in the morning light."
    fixed = correct(rec, text)
    assert fixed == "the garden is green and full of flowers in the morning light.\nthat is all for now"
    assert all(C.score(rec, fixed)["strict"])
    assert correct(rec, fixed) == fixed  # an answer that already follows is left alone
    more = {"prompt": "p", "instruction_id_list": ["length_constraints:number_words"],
            "kwargs": [{"num_words": 300, "relation": "at least"}]}
    assert correct(more, text) is None  # no rule adds words: the sample must meet it itself
    b = _built([["Bad Answer One", "Bad Answer Two, Really"]], [[False, False]])
    b.prompts["train"][0].update(instruction_id_list=["change_case:english_lowercase"], kwargs=[{}],
                                 prompt="Say something.")
    rows, counts = setting_rows(b, IFSettingSpec("c", "corrected"), seed=0)
    assert counts["corrected"] == 1 and counts["tied"] == 0
    assert rows[0]["chosen"][0]["content"] == rows[0]["rejected"][0]["content"].lower()  # a minimal pair
    assert setting_rows(b, IFSettingSpec("base"), seed=0)[1]["tied"] == 1


def test_flip_on_corrected_swaps_that_share_of_its_pairs_corrected_ones_included():
    """Noisy labels on data whose labels carry information: a share ``flip`` of the corrected
    setting's pairs, minimal pairs included, have chosen and rejected swapped, and counted."""
    n = 400
    mixed_case = ["The Garden Is Green And Full Of Flowers In The Morning Light.",  # English for langdetect
                  "The Sun Is Warm Over The Quiet Little Town Today."]
    b = _built([mixed_case] * n + [["good", "bad"]] * n,
               [[False, False]] * n + [[True, False]] * n)
    for rec in b.prompts["train"]:
        rec.update(instruction_id_list=["change_case:english_lowercase"], kwargs=[{}], prompt=f"Say {rec['key']}.")
    clean, clean_counts = setting_rows(b, IFSettingSpec("c", "corrected"), seed=0)
    rows, counts = setting_rows(b, IFSettingSpec("c-0.3", "corrected", 0.3), seed=0)
    assert clean_counts["flipped"] == 0 and counts["corrected"] == clean_counts["corrected"] == n
    assert counts["rows"] == clean_counts["rows"] == 2 * n

    def swapped(r):  # a corrected answer is the lowercase one; a good one is "good"
        c = r["chosen"][0]["content"]
        return c == "bad" or (c != "good" and c != c.lower())

    assert not any(swapped(r) for r in clean)
    minimal = [swapped(r) for r in rows if r["chosen"][0]["content"] not in ("good", "bad")]
    assert sum(swapped(r) for r in rows) == counts["flipped"]
    assert 0.22 < counts["flipped"] / (2 * n) < 0.38 and 0.2 < sum(minimal) / n < 0.4


def test_answer_lengths_count_the_answers_at_the_budget(tmp_path):
    module = benchmark_script("ifeval_answer_lengths")
    words = str.split  # a tokenizer stand-in: one token per word
    got = module.lengths(["a b c d", "a b", "a b c"], words, budget=4, slack=1)
    assert got == {"answers": 3, "mean_tokens": 3.0, "at_budget": 2}
    assert module.lengths(["a b c"], words, budget=4, slack=0)["at_budget"] == 0
    run = tmp_path / "run"
    for cell in ("sft/base/seed-0", "dpo/base/seed-0", "dpo/noisy/seed-0"):
        (run / "cells" / cell / "eval").mkdir(parents=True)
    (run / "cells" / "sft/base/seed-0/eval/model_outputs.json").write_text("[]")
    (run / "cells" / "dpo/noisy/seed-0/eval/model_outputs.json").write_text("[]")
    # the start first, then the finished cells only (dpo/base has no outputs yet)
    assert [label for label, _ in module.answer_files(run)] == ["start model", "dpo/noisy/seed-0", "sft/base/seed-0"]
    for bad in (["--slack", "-1"], ["--start-budget", "0"]):  # refused before any work
        with pytest.raises(SystemExit) as e:
            module.main([str(run), *bad])
        assert e.value.code == 2
    with pytest.raises(SystemExit) as e:  # not a run folder
        module.main([str(tmp_path / "nothing")])
    assert e.value.code == 2
