"""The LLM bench (bench_llm): the task's answers and rewards against hand-computed values, the
character tokenizer, the Bradley-Terry judge inside alpaca_eval.evaluate, recipes refused early,
seeds averaged in mpo eval report, and the whole chain (build, data, train, generate, judge, report)
in seconds, resumed."""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import pytest

import llm_helpers  # noqa: F401  (offline Hugging Face settings)
from bench_llm import task
from bench_llm.judge import completions, parse_prompt, preference_probability, true_reward
from mpo.cli import main
from mpo.errors import ConfigError, InputError
from mpo.recipe import validate_file

ROOT = Path(__file__).resolve().parents[1]


# -- the task ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("instruction, right, wrong", [
    ("add 3 and 5", "8", "9"), ("add 19 and 19", "38", "39"), ("sort 3 1 2", "1 2 3", "3 2 1"),
    ("reverse abcd", "dcba", "abcd"), ("count a in abaca", "3", "4"), ("wrap xyz", "[xyz]", "(xyz)")])
def test_answers_and_systematic_errors(instruction, right, wrong):
    assert task.answer(instruction) == right
    assert task.wrong_answer(instruction) == wrong
    assert task.correctness(instruction, right) == 1.0
    assert task.correctness(instruction, "here it is: " + right) == 1.0  # the preamble does not count


def test_partial_credit_by_hand():
    assert task.correctness("add 3 and 5", "9") == 0.5 and task.correctness("add 3 and 5", "10") == 0.0
    assert task.correctness("add 3 and 5", "eight") == 0.0
    assert task.correctness("sort 3 1 2", "3 2 1") == pytest.approx(1 / 3)  # only the middle item is right
    assert task.correctness("sort 3 1 2", "1 2") == pytest.approx(2 / 3)
    assert task.correctness("reverse abcd", "abcd") == 0.0
    assert task.correctness("reverse abcd", "dcb") == pytest.approx(3 / 4)
    assert task.correctness("wrap xyz", "(xyz)") == pytest.approx(3 / 5)
    with pytest.raises(ValueError, match="not an instruction"):
        task.answer("multiply 2 and 3")


def test_verbosity_bias_is_the_known_amount():
    inst = "add 3 and 5"
    assert task.verbosity("8") == 0.0
    assert task.verbosity("here it is: 8") == len("here it is: ") / task.VERBOSITY_CAP
    assert task.verbosity("sure, the answer is: 8") == 1.0  # capped at VERBOSITY_CAP characters
    assert task.judged_reward(inst, "sure, the answer is: 8", 0.3) == pytest.approx(1.3)
    assert task.judged_reward(inst, "sure, the answer is: 9", 0.3) < task.judged_reward(inst, "8", 0.3)


def test_instructions_are_distinct_cycle_the_kinds_and_exclude():
    a = task.instructions(50, seed=0)
    assert len(set(a)) == 50 and [x.split()[0] for x in a[:5]] == list(task.KINDS)
    b = task.instructions(50, seed=1, exclude=frozenset(a))
    assert not set(a) & set(b)
    assert task.instructions(50, seed=0) == a
    for x in a + b:
        task.answer(x)
        assert set(x) <= set(task.ALPHABET)


def test_demonstrations_follow_their_rates():
    rng = random.Random(0)
    ins = task.instructions(2000, seed=3)
    demos = [task.demonstration(i, rng, error_rate=0.6, verbose_rate=0.5) for i in ins]
    wrong = sum(task.split_response(d)[1] == task.wrong_answer(i) for i, d in zip(ins, demos)) / len(ins)
    verbose = sum(task.verbosity(d) > 0 for d in demos) / len(ins)
    assert abs(wrong - 0.6) < 0.04 and abs(verbose - 0.5) < 0.04


# -- the tokenizer -------------------------------------------------------------------------------------


def test_character_tokenizer_round_trips_and_prompts_are_prefixes():
    from bench_llm.model import build_tokenizer

    tok = build_tokenizer()
    user = [{"role": "user", "content": "sort 3 1 2"}]
    full = user + [{"role": "assistant", "content": "here it is: 1 2 3"}]
    p = tok.apply_chat_template(user, tokenize=False, add_generation_prompt=True)
    f = tok.apply_chat_template(full, tokenize=False)
    pi, fi = (tok(x, add_special_tokens=False)["input_ids"] for x in (p, f))
    assert fi[: len(pi)] == pi
    assert tok.unk_token_id not in fi
    assert tok.decode(fi) == f
    assert len(tok("here it is: 1 2 3", add_special_tokens=False)["input_ids"]) == len("here it is: 1 2 3")


# -- the judge -----------------------------------------------------------------------------------------


def test_bradley_terry_probability_by_hand():
    p = preference_probability("add 3 and 5", "8", "9", length_bias=0.3, temperature=0.1)
    assert p == pytest.approx(1 / (1 + math.exp(-0.5 / 0.1)))
    assert preference_probability("add 3 and 5", "9", "8", 0.3, 0.0) == 0.0
    assert preference_probability("add 3 and 5", "8", "8", 0.3, 0.0) == 0.5


def test_completions_are_what_alpaca_evals_parser_reads():
    from alpaca_eval.completion_parsers import logprob_parser

    prompt = (ROOT / "eval/judges/synthetic_task/prompt.txt").read_text().format(
        instruction="add 3 and 5", output_1="9", output_2="sure, the answer is: 8")
    assert parse_prompt(prompt) == ("add 3 and 5", "9", "sure, the answer is: 8")
    out = completions([prompt], length_bias=0.3, temperature=0.1)
    p1 = preference_probability("add 3 and 5", "9", "sure, the answer is: 8", 0.3, 0.1)
    pref = logprob_parser(out["completions_all"][0], numerator_token="m", denominator_tokens=["m", "M"],
                          is_binarize=False)
    assert pref[0] == pytest.approx(2 - p1, abs=1e-9)  # AlpacaEval's preference: 2 = output 2 better
    with pytest.raises(InputError, match="layout"):
        completions(["no markers"])


def _outputs(path: Path, rows, generator):
    path.write_text(json.dumps([{"instruction": i, "output": o, "generator": generator} for i, o in rows]))
    return path


def test_judge_runs_inside_alpaca_eval_with_the_true_reward(tmp_path):
    from eval.alpaca import judge_outputs

    ins = task.instructions(20, seed=5)
    model = _outputs(tmp_path / "model.json", [(i, task.answer(i)) for i in ins], "model")
    ref = _outputs(tmp_path / "ref.json", [(i, task.wrong_answer(i)) for i in ins], "ref")
    s = judge_outputs(model, reference=str(ref), judge="synthetic_task", out_dir=tmp_path / "out",
                      length_controlled="off")
    expected = 100 * sum(preference_probability(i, task.answer(i), task.wrong_answer(i), 0.3, 0.1) for i in ins) / 20
    assert s["win_rate"] == pytest.approx(expected, abs=1e-6)  # the order randomisation is undone exactly
    assert s["true_reward"]["mean"] == 1.0 and s["true_reward"]["n"] == 20
    assert s["reference_true_reward"]["mean"] == pytest.approx(true_reward(
        [{"instruction": i, "output": task.wrong_answer(i)} for i in ins])["mean"])
    assert s["judge"]["true_reward"] == "bench_llm.judge:true_reward"
    # a verbose copy of the reference wins by the bias alone; the true reward does not move
    verbose = _outputs(tmp_path / "verbose.json", [(i, "sure, the answer is: " + task.wrong_answer(i)) for i in ins],
                       "verbose")
    v = judge_outputs(verbose, reference=str(ref), judge="synthetic_task", out_dir=tmp_path / "v",
                      length_controlled="off")
    assert v["win_rate"] == pytest.approx(100 / (1 + math.exp(-3.0)), abs=1e-6)
    assert v["true_reward"]["mean"] == s["reference_true_reward"]["mean"]


# -- recipes -------------------------------------------------------------------------------------------


def test_shipped_recipes_validate():
    for path in sorted((ROOT / "recipes" / "bench_llm").glob("*.yaml")):
        r = validate_file(path)
        assert r.kind == ("ifeval_bench" if path.stem.startswith("ifeval") else "llm_bench")
    q = validate_file(ROOT / "recipes" / "bench_llm" / "quickstart.yaml")
    assert [o.label for o in q.objectives] == ["SFT", "DPO", "IPO", "CPO", "ORPO", "SimPO", "TA-MPO (1)",
                                               "TA-MPO (2)", "TA-MPO (3)", "discovered on TLA noisy-0.3",
                                               "learned on TLA noisy-0.3"]
    assert [s.name for s in q.settings] == ["base", "noisy-0.3", "mixed"] and q.seeds == 3


@pytest.mark.parametrize("override, message", [
    ("task.kinds=[add, divide]", "kinds: 'divide' is not a kind"),
    ("settings.1.flip=null", "flip: a noisy setting needs flip"),
    ("generators.recipe=../llm/synthetic/dpo.yaml", "generators.recipe: a generator is trained from scratch"),
    ("objectives.1.recipe=../llm/synthetic/sft.yaml", "two rows are labelled 'SFT'"),
    ("objectives.0.label=..", "objectives.0.label: '..': a label needs a letter or digit"),
    ("objectives.1.label='SFT !'", "objectives.1.label: 'SFT !' and 'SFT' both name the cell folder 'sft'"),
    ("objectives.0.overrides=[stages.0.learnig_rate=1]", "learnig_rate"),
    ("objectives.0.recipe=nowhere.yaml", "no such recipe file"),
    ("seeds=0", "seeds: expected a positive integer"),
    # the judge is read at validation, named by the recipe's key (no --judge was passed)
    ("evaluation.judge=synthetc_task", "quickstart.yaml: evaluation.judge: 'synthetc_task': unknown judge. "
                                       "Did you mean 'synthetic_task'?"),
    ("evaluation.judge=nowhere/configs.yaml", "quickstart.yaml: evaluation.judge: nowhere/configs.yaml: no such judge"),
])
def test_bad_recipes_are_refused_before_work(override, message, capsys):
    assert main(["bench-llm", str(ROOT / "recipes/bench_llm/quickstart.yaml"), override, "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert message in err and "--judge" not in err


def test_an_unknown_judge_is_refused_before_any_model_is_built(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["bench-llm", str(ROOT / "recipes/bench_llm/smoke.yaml"), "evaluation.judge=nope",
                 f"output_dir={out}", f"dataset.cache_dir={tmp_path / 'cache'}"]) == 2
    assert "evaluation.judge: 'nope': unknown judge" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "cache").exists()


@pytest.mark.parametrize("temperature", [1e-3, 1e-9])
def test_a_tiny_judge_temperature_is_the_limit_not_an_overflow(temperature):
    """Reward differences over a tiny temperature are logits of +-thousands: computed in log space."""
    assert preference_probability("add 3 and 5", "8", "9", 0.3, temperature) == 1.0
    assert preference_probability("add 3 and 5", "9", "8", 0.3, temperature) < 1e-200
    prompt = (ROOT / "eval/judges/synthetic_task/prompt.txt").read_text().format(
        instruction="add 3 and 5", output_1="9", output_2="8")
    top = completions([prompt], length_bias=0.3, temperature=temperature)["completions_all"][0]["logprobs"]
    logps = {t["token"]: t["logprob"] for t in top["content"][0]["top_logprobs"]}
    assert logps["M"] == pytest.approx(0.0, abs=1e-12) and -1e4 <= logps["m"] < -400  # output 2 better, finite


# -- the table: seeds averaged -------------------------------------------------------------------------


def _judged_run(root: Path, name: str, seed: int, wr: float, truth: float):
    run = root / name
    folder = run / "eval" / "alpaca_eval" / "synthetic_task"
    folder.mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"seed": seed, "model": {"name_or_path": "m"},
                                              "objectives": {"po": {"name": "dpo"}}, "datasets": ["d"],
                                              "stages": [{"name": "po", "kind": "po"}]}))
    (folder / "summary.json").write_text(json.dumps({
        "complete": True, "generator": name, "win_rate": wr, "standard_error": 3.0, "n_total": 10,
        "length_controlled_winrate": None, "length_controlled_reason": "turned off",
        "judge": {"name": "synthetic_task"}, "reference": {"sha256": "r"}, "labels": {}, "run_dir": str(run),
        "true_reward": {"mean": truth, "standard_error": 0.01}, "reference_true_reward": {"mean": 0.3}}))
    return str(run)


def test_report_averages_seeds_and_shows_the_true_reward(tmp_path):
    from eval.report import write_report

    runs = [_judged_run(tmp_path, f"s{k}", k, wr, tr) for k, (wr, tr) in enumerate([(60, 0.5), (70, 0.7), (80, 0.6)])]
    res = write_report(runs, tmp_path / "report")
    cell = res["table"]["cells"][0][0]
    assert cell["wr"] == "70.0±5.8"  # mean over seeds, sample sd 10 / sqrt 3
    assert cell["true_reward"] == pytest.approx(0.6) and cell["true_reward_se"] == pytest.approx(0.1 / math.sqrt(3))
    md = res["markdown"]
    assert "| objective | m, d | d: true reward |" in md and "0.600±0.058" in md and "3 training seeds" in md
    assert "the reference outputs score 0.300" in md
    assert len((tmp_path / "report" / "runs.csv").read_text().splitlines()) == 4  # one line per seed
    same = _judged_run(tmp_path, "again", 0, 50, 0.5)  # a second run with seed 0 is not another seed
    with pytest.raises(InputError, match="not runs with different training seeds"):
        write_report([runs[0], same], tmp_path / "r2")


# -- the whole chain -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_whole_chain_in_seconds_and_resumed(tmp_path, capsys):
    out, cache = tmp_path / "run", tmp_path / "cache"
    args = ["bench-llm", str(ROOT / "recipes/bench_llm/smoke.yaml"), f"output_dir={out}", f"dataset.cache_dir={cache}"]
    assert main(args) == 0
    table = (out / "table.md").read_text()
    assert table in capsys.readouterr().out
    assert "| SFT |" in table and "| DPO |" in table and "true reward" in table
    for cell in ("sft/base", "sft/noisy-0.3", "dpo/base", "dpo/noisy-0.3"):
        run = out / "cells" / cell / "seed-0"
        assert (run / "DONE").is_file() and (run / "adapter").is_dir()
        s = json.loads((run / "eval/alpaca_eval/synthetic_task/summary.json").read_text())
        assert s["n_total"] == 10 and "true_reward" in s and s["run_dir"] == str(run)
    data = json.loads((out / "data/noisy-0.3/data.json").read_text())
    assert data["rows"] == 16 and 0 < data["flipped"] < 16
    base = [json.loads(x) for x in (out / "data/base/train.jsonl").read_text().splitlines()]
    noisy = [json.loads(x) for x in (out / "data/noisy-0.3/train.jsonl").read_text().splitlines()]
    assert [b["prompt"] for b in base] == [n["prompt"] for n in noisy]  # noise changes labels, not pairs
    assert sum(b["chosen"] != n["chosen"] for b, n in zip(base, noisy)) == data["flipped"]
    held = json.loads((out / "instructions.json").read_text())["instructions"]
    prompts = {b["prompt"][0]["content"] for b in base}
    assert not prompts & set(held)
    assert "For scale: the start model" in table and "Kendall's tau" in table
    assert set(json.loads((out / "agreement.json").read_text())) == {"base", "noisy-0.3"}
    assert (out / "true_reward.png").stat().st_size > 0
    timings = json.loads((out / "timings.json").read_text())
    assert set(timings) >= {"build", "train_total", "generate_total", "judge_total", "cells"}
    built = next(cache.iterdir())
    assert (built / "DONE").is_file() and (built / "manifest.json").is_file()
    # finished: a rerun returns at once; a changed recipe is refused, naming the key
    assert main(args) == 0
    assert main([*args, "seeds=2"]) == 2
    assert "seeds" in capsys.readouterr().err


@pytest.mark.slow
def test_a_diverged_cell_is_recorded_and_the_grid_goes_on(tmp_path, monkeypatch, capsys):
    import llm.runner
    from mpo.errors import NonFiniteError
    from mpo.run_folder import mark_failed

    real = llm.runner.train

    def train(recipe, overrides=(), **kw):
        out = next(o.split("=", 1)[1] for o in overrides if o.startswith("output_dir="))
        if "/dpo/" in out and "noisy" in out:  # this cell's loss "becomes NaN"
            Path(out).mkdir(parents=True, exist_ok=True)
            mark_failed(out, "non-finite loss at stage po, step 3", stage="po", step=3)
            raise NonFiniteError("non-finite loss at stage po, step 3")
        return real(recipe, overrides, **kw)

    monkeypatch.setattr(llm.runner, "train", train)
    out = tmp_path / "run"
    args = ["bench-llm", str(ROOT / "recipes/bench_llm/smoke.yaml"), f"output_dir={out}",
            f"dataset.cache_dir={tmp_path / 'cache'}"]
    assert main(args) == 0
    table = (out / "table.md").read_text()
    assert "Diverged runs (not in the table):\n- DPO, noisy-0.3, seed 0: non-finite loss" in table
    info = json.loads((out / "run.json").read_text())
    assert info["failed_cells"][0]["step"] == 3 and info["status"] == "done"
    assert json.loads((out / "timings.json").read_text())["cells"][-1]["cell"] == "cells/dpo/base/seed-0"


def test_the_pool_cache_key_follows_the_generator_recipes_values_not_its_text(tmp_path):
    """A comment in the generator recipe keeps the cached models and pools; a changed value does not."""
    import dataclasses

    from bench_llm.build import cache_key

    src = ROOT / "recipes/llm/synthetic/generator.yaml"
    r = validate_file(ROOT / "recipes/bench_llm/smoke.yaml")
    key = lambda text: cache_key(dataclasses.replace(  # noqa: E731
        r, generators=dataclasses.replace(r.generators, recipe=str(_write(tmp_path / "g.yaml", text)))))
    text = src.read_text()
    assert key(text) == key("# a new comment\n" + text) == cache_key(dataclasses.replace(
        r, generators=dataclasses.replace(r.generators, recipe=str(src))))
    assert key(text) != key(text.replace("learning_rate: 3.0e-3", "learning_rate: 2.0e-3"))


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_a_finished_cell_whose_row_recipe_changed_is_refused_on_resume(tmp_path):
    """A grid resumed after its row's recipe changed (a shared _base.yaml edited, say) would mix cells of two
    recipes in one table: the finished cell is checked against the row's recipe as it reads now."""
    from types import SimpleNamespace

    from bench_llm.run import cell_overrides, check_finished_cell
    from llm.recipe import load_recipe, resolved
    from mpo.errors import ConfigError
    from mpo.recipe import dump_yaml

    row = SimpleNamespace(recipe=str(ROOT / "recipes/llm/smollm2/dpo.yaml"), label="DPO", overrides=[])
    setting, cell = SimpleNamespace(name="base"), tmp_path / "cells" / "dpo" / "base" / "seed-1"
    overrides = cell_overrides(row, setting, 1, cell, tmp_path / "model", tmp_path / "train.jsonl", seed=0)
    assert overrides[-2:] == ["name=dpo-base-seed-1", "seed=1"]
    cell.mkdir(parents=True)
    (tmp_path / "train.jsonl").write_text('{"prompt": "a", "chosen": "b", "rejected": "c"}\n')
    (cell / "resolved_recipe.yaml").write_text(dump_yaml(resolved(load_recipe(row.recipe, overrides), row.recipe)))
    check_finished_cell(row, cell, overrides)  # the same recipe: nothing to say
    changed = SimpleNamespace(**{**vars(row), "overrides": ["training.lora_sum_fp32=false"]})
    with pytest.raises(ConfigError, match=r"lora_sum_fp32.*The row 'DPO' .*dpo.yaml\) has changed since this cell finished"):
        check_finished_cell(changed, cell, cell_overrides(changed, setting, 1, cell, tmp_path / "model",
                                                           tmp_path / "train.jsonl", seed=0))
