"""LLM recipes: every shipped recipe validates, the Table 2 grid carries the thesis's numbers, mistakes
fail before anything loads (file, key path, nearest key), bases and overrides merge as documented,
and validation never imports torch."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import mpo
from llm.recipe import load_recipe, recipe_from_dict
from mpo.recipe import resolve_bases
from mpo.cli import main
from mpo.errors import ConfigError
from mpo.recipe import apply_overrides, validate_file

ROOT = Path(__file__).resolve().parents[1]
RECIPES = sorted((ROOT / "recipes" / "llm").rglob("*.yaml"))
CELLS = sorted((ROOT / "recipes" / "llm").glob("*.yaml"))

MODELS = {"gemma-7b": "google/gemma-7b", "mistral-7b-v0.3": "mistralai/Mistral-7B-v0.3"}
DATASETS = {"dpo-mix-7k": "argilla/dpo-mix-7k", "capybara-7k": "argilla/distilabel-capybara-dpo-7k-binarized"}
OBJECTIVES = {"cpo": ("cpo", None), "orpo": ("orpo", None), "dpo": ("dpo", None), "simpo": ("simpo", None),
              "ta-mpo-1-linear": ("ta_mpo", "linear"), "ta-mpo-2-quadratic": ("ta_mpo", "quadratic"),
              "ta-mpo-3-sigmoid": ("ta_mpo", "sigmoid")}


def test_every_shipped_recipe_validates():
    assert len(RECIPES) >= 29
    for path in RECIPES:
        r = validate_file(path)  # the path `mpo validate` takes (kind: llm -> llm.recipe.recipe_from_dict)
        assert r.kind == "llm"
        assert load_recipe(path).stages == r.stages


def test_the_table2_grid_has_the_thesis_hyperparameters():
    seen = set()
    for path in CELLS:
        model_key, data_key, obj_key = path.stem.split("_")
        r = load_recipe(path)
        if obj_key.startswith("discovered-"):  # beside the grid: a discovered objective from its file
            found = Path(r.objective.file)
            assert found.parent == ROOT / "recipes" / "discover" / "found"  # a search's answer, shipped
            assert r.stage_objective(0).to_dict() == mpo.load_objective(found).to_dict()
            assert r.model.name_or_path == MODELS[model_key] and r.output_dir == f"runs/llm/{path.stem}"
            continue
        seen.add((model_key, data_key, obj_key))
        assert r.model.name_or_path == MODELS[model_key]
        assert [d.name for d in r.data.train] == [DATASETS[data_key]]
        assert r.data.train[0].columns.prompt is None  # both datasets carry the prompt inside the conversations
        assert (r.peft.r, r.peft.lora_alpha, r.peft.lora_dropout) == (128, 256, 0.05)
        t = r.training
        assert (t.per_device_train_batch_size, t.gradient_accumulation_steps, t.max_length) == (2, 32, 2048)
        name, schedule = OBJECTIVES[obj_key]
        obj = r.stage_objective(len(r.stages) - 1)
        assert obj.name == name
        if "beta" in obj.params:
            assert obj.params["beta"] == 0.05
        if schedule:
            assert obj.params["schedule"] == schedule
        if name in ("dpo", "simpo"):  # 3 epochs SFT at 5e-5, then 1 epoch PO at 5e-7
            assert [(s.kind, s.epochs, s.learning_rate) for s in r.stages] == [("sft", 3, 5e-5), ("po", 1, 5e-7)]
            assert r.stage_objective(0).name == "sft"
        else:  # 4 epochs at 5e-5
            assert [(s.kind, s.epochs, s.learning_rate) for s in r.stages] == [("po", 4, 5e-5)]
        assert r.output_dir == f"runs/llm/{path.stem}"
    assert seen == {(m, d, o) for m in MODELS for d in DATASETS for o in OBJECTIVES}


def test_validation_imports_no_torch():
    # what `mpo validate` runs for kind: llm, plus the import of the `mpo train` front end (other front
    # ends' imports are their own business)
    code = ("import sys, argparse; from mpo.recipe import validate_file; import llm.cli; "
            "llm.cli.register(argparse.ArgumentParser().add_subparsers()); "
            "[validate_file(p) for p in sys.argv[1:]]; "
            "heavy = [m for m in ('torch', 'transformers', 'trl', 'peft', 'datasets') if m in sys.modules]; "
            "assert not heavy, heavy")
    res = subprocess.run([sys.executable, "-c", code, *map(str, CELLS[:4])], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr + res.stdout


# ------------------------------------------------------------------------------------------------
# Mistakes fail at once, naming file, key path and the nearest key
# ------------------------------------------------------------------------------------------------

GOOD = {
    "kind": "llm",
    "model": {"name_or_path": "some/model"},
    "data": {"train": [{"name": "some/data"}]},
    "objective": {"name": "dpo", "params": {"beta": 0.1}},
    "stages": [{"name": "sft", "kind": "sft", "epochs": 1}, {"name": "po", "learning_rate": 5e-7}],
}


def mutate(path: str, value):
    d = copy.deepcopy(GOOD)
    if value is DELETE:
        parts = path.split(".")
        node = d
        for p in parts[:-1]:
            node = node[int(p)] if isinstance(node, list) else node[p]
        node.pop(int(parts[-1]) if isinstance(node, list) else parts[-1])
        return d
    return apply_overrides(d, [f"{path}={yaml.safe_dump(value, default_flow_style=True).strip()}"])


DELETE = object()


def test_good_recipe_validates():
    r = recipe_from_dict(GOOD, "r.yaml")
    assert r.stage_objective(0).name == "sft" and r.stage_objective(0).params["length_normalize"] is True
    assert r.stage_objective(1).describe().startswith("dpo(beta=0.1")


def test_the_stage_plan_is_built_once_and_kept_by_resolved(monkeypatch):
    """Validation builds each stage's objective and training arguments once; resolved() and the
    runner's stage_objective / stage_training read the same objects."""
    import llm.recipe as llm_recipe

    built = []
    real = llm_recipe._stage_objective
    monkeypatch.setattr(llm_recipe, "_stage_objective", lambda *a: built.append(a[1]) or real(*a))
    r = recipe_from_dict(GOOD, "r.yaml")
    assert built == [0, 1]
    rr = llm_recipe.resolved(r, "recipes/llm/my_run.yaml")
    assert rr.name == "my_run" and rr.stage_objective(1) is r.stage_objective(1)
    assert rr.stage_training(0) is r.stage_training(0) and built == [0, 1]


@pytest.mark.parametrize("path,value,message", [
    ("training.logging_step", 5, "r.yaml: training.logging_step: unknown key. Did you mean 'logging_steps'?"),
    ("stages.0.epoch", 2, "r.yaml: stages.0.epoch: unknown key. Did you mean 'epochs'?"),
    ("modle", {"name_or_path": "x"}, "r.yaml: modle: unknown key. Did you mean 'model'?"),
    ("stages.0.kind", "sfft", "stages.0.kind: expected one of 'sft', 'po', got 'sfft'. Did you mean 'sft'?"),
    ("training.per_device_train_batch_size", "2", "training.per_device_train_batch_size: expected an integer, got '2'"),
    ("peft.r", 0, "r.yaml: peft: r: expected a positive integer"),
    ("data.train.0.fraction", 0.0, "data.train.0: fraction: expected a number in (0, 1]"),
    ("model.dtype", "bf16", "model.dtype: expected one of 'auto', 'bfloat16', 'float16', 'float32', got 'bf16'"),
    ("objective.params.betta", 0.1, "r.yaml: objective.params: objective 'dpo' has no hyper-parameter 'betta'"),
    ("objective.params.beta", -1.0, "objective.params: objective 'dpo', hyper-parameter 'beta': must be > 0"),
    ("objective.name", "dpoo", "r.yaml: objective.name: unknown objective 'dpoo'"),
    ("objective.file", "missing.json", "objective: expected exactly one of 'name'"),
    ("stages.1.objective", {"name": "simpo", "params": {"gama": 1}}, "stages.1.objective.params: objective 'simpo' has no hyper-parameter 'gama'"),
    ("stages.1.training", {"logging_step": 3}, "stages.1.training.logging_step: unknown key. Did you mean 'logging_steps'?"),
    ("stages.0", DELETE, "r.yaml: stages.0: objective 'dpo' is two-step"),
    ("stages.1.name", "sft", "stages.1.name: stage name 'sft' is used twice"),
    ("stages.0.name", "a b", "stages.0: name: expected letters"),
    ("stages", [], "r.yaml: stages: expected at least one stage"),
    ("model.load_in_4bit", True, None),  # fine with LoRA
    ("tokenizer.chat_template", "zephir", "tokenizer.chat_template: expected a template name"),
    ("data.train.0.name", "nowhere/prefs.jsonl", "data.train.0.name: no such data file"),
    ("model.adapter", "nowhere/adapter", "model.adapter: no such adapter folder"),
])
def test_mistakes_name_file_and_key(path, value, message):
    data = mutate(path, value)
    if message is None:
        recipe_from_dict(data, "r.yaml")
        return
    with pytest.raises(ConfigError) as e:
        recipe_from_dict(data, "r.yaml")
    assert message in str(e.value), str(e.value)


def test_chat_template_nearest_name():
    with pytest.raises(ConfigError, match="Did you mean 'zephyr'"):
        recipe_from_dict(mutate("tokenizer.chat_template", "zephir"), "r.yaml")


def test_two_step_objectives_need_an_sft_stage():
    one_stage = {**GOOD, "stages": [{"name": "po", "kind": "po"}]}
    for name in ("dpo", "ipo", "simpo", "mpo_2s", "rdpo", "kto", "fdpo"):
        with pytest.raises(ConfigError, match=rf"stages.0: objective '{name}' is two-step.*Add a stage.*is_sft_checkpoint"):
            recipe_from_dict({**one_stage, "objective": {"name": name}}, "r.yaml")
    for name in ("cpo", "orpo", "ta_mpo", "mpo_1s", "sft", "slic"):  # one-step objectives
        recipe_from_dict({**one_stage, "objective": {"name": name}}, "r.yaml")
    # a model that is already supervised fine-tuned may go straight to DPO (its reference: the model itself)
    recipe_from_dict({**one_stage, "model": {"name_or_path": "x-sft", "is_sft_checkpoint": True}}, "r.yaml")
    # an SFT stage *after* the PO stage does not count
    with pytest.raises(ConfigError, match="two-step"):
        recipe_from_dict({**GOOD, "stages": [GOOD["stages"][1], GOOD["stages"][0]]}, "r.yaml")


def test_po_stage_needs_an_objective_and_sft_stage_no_reference():
    with pytest.raises(ConfigError, match="stages.1.objective: a 'po' stage needs an objective"):
        recipe_from_dict({k: v for k, v in GOOD.items() if k != "objective"}, "r.yaml")
    bad = mutate("stages.0.objective", {"name": "dpo"})
    with pytest.raises(ConfigError, match="an 'sft' stage trains without a reference"):
        recipe_from_dict(bad, "r.yaml")
    with pytest.raises(ConfigError, match="model.load_in_4bit: 4-bit weights cannot be trained directly"):
        recipe_from_dict({**mutate("model.load_in_4bit", True), "peft": None}, "r.yaml")


def test_objective_files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    found = mpo.learned_objective("orpo", lam=0.2)
    mpo.save_objective(found, tmp_path / "found.json", {"task": "tla"})
    data = {**GOOD, "objective": {"file": "found.json"}, "stages": [{"name": "po"}]}
    r = recipe_from_dict(data, str(tmp_path / "r.yaml"))
    assert r.objective.file == str(tmp_path / "found.json")  # made absolute for the resolved recipe
    assert r.stage_objective(0).to_dict() == found.to_dict()
    r = recipe_from_dict({**data, "objective": {"file": "found.json", "params": {"lam": 0.5}}}, "r.yaml")
    assert r.stage_objective(0).params["lam"] == 0.5
    with pytest.raises(ConfigError, match="objective.file: no such objective file 'lost.json'"):
        recipe_from_dict({**data, "objective": {"file": "lost.json"}}, "r.yaml")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ConfigError, match="objective.file: .*not valid JSON"):
        recipe_from_dict({**data, "objective": {"file": "bad.json"}}, "r.yaml")
    two_step = mpo.learned_objective("dpo")  # a learned objective that needs a reference
    assert two_step.needs_reference
    mpo.save_objective(two_step, tmp_path / "two.json")
    with pytest.raises(ConfigError, match="is two-step"):
        recipe_from_dict({**data, "objective": {"file": "two.json"}}, "r.yaml")


# ------------------------------------------------------------------------------------------------
# base: and overrides
# ------------------------------------------------------------------------------------------------


def write(path: Path, data) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_bases_merge_mappings_replace_lists_and_other_objectives(tmp_path):
    base = write(tmp_path / "base.yaml", {**GOOD, "training": {"logging_steps": 7, "save_steps": 9},
                                         "objective": {"name": "dpo", "params": {"beta": 0.3}}})
    cell = write(tmp_path / "cell.yaml", {"kind": "llm", "base": "base.yaml", "training": {"save_steps": 11},
                                          "objective": {"name": "orpo", "params": {"lam": 0.2}},
                                          "stages": [{"name": "only", "kind": "po", "epochs": 2}]})
    r = load_recipe(cell)
    assert (r.training.logging_steps, r.training.save_steps) == (7, 11)  # merged key by key
    assert [s.name for s in r.stages] == ["only"]  # lists replace
    assert r.objective.params == {"lam": 0.2}  # another objective replaces (no beta carried over)
    same = write(tmp_path / "same.yaml", {"base": "base.yaml", "objective": {"name": "dpo", "params": {"beta": 0.05}}})
    assert load_recipe(same).objective.params == {"beta": 0.05}
    # overrides reach keys that only the base defines, by `mpo validate --set` and `mpo train` alike
    for r in (load_recipe(same, ["stages.1.learning_rate=1e-6", "training.logging_steps=3"]),
              validate_file(same, ["stages.1.learning_rate=1e-6", "training.logging_steps=3"])):
        assert (r.stages[1].learning_rate, r.stages[0].learning_rate, r.training.logging_steps) == (1e-6, 5e-5, 3)
    r = load_recipe(same, ["stages.1.learning_rate=2e-6"])
    assert r.stages[1].learning_rate == 2e-6
    assert "base" not in resolve_bases(yaml.safe_load(same.read_text()), str(same))


def test_one_loading_order_for_validate_and_train(tmp_path):
    """Overrides apply after the base: merge in every command, so an override of the objective's name on a
    recipe inheriting TA-MPO keeps TA-MPO's parameters, and both commands say so the same way."""
    write(tmp_path / "base.yaml", {**GOOD, "objective": {"name": "ta_mpo", "params": {"beta": 0.5, "gamma": 0.2}},
                                   "stages": [{"name": "only", "kind": "po", "epochs": 1}]})
    top = write(tmp_path / "top.yaml", {"kind": "llm", "base": "base.yaml"})
    errors = []
    for loader in (load_recipe, validate_file):
        with pytest.raises(ConfigError) as e:
            loader(top, ["objective.name=orpo"])
        errors.append(str(e.value))
    assert errors[0] == errors[1] and "objective.params" in errors[0] and "no hyper-parameter" in errors[0]
    # replacing the whole mapping is how to switch objective
    r = load_recipe(top, ["objective={name: orpo, params: {lam: 0.3}}"])
    assert r.objective.name == "orpo" and r.objective.params == {"lam": 0.3}


def test_base_errors(tmp_path):
    a = write(tmp_path / "a.yaml", {"base": "b.yaml", **GOOD})
    write(tmp_path / "b.yaml", {"base": "a.yaml"})
    with pytest.raises(ConfigError, match="cycle"):
        load_recipe(a)
    c = write(tmp_path / "c.yaml", {"base": "nope.yaml", **GOOD})
    with pytest.raises(ConfigError, match=r"c.yaml: base: no such recipe file 'nope.yaml'"):
        load_recipe(c)


# ------------------------------------------------------------------------------------------------
# Command line
# ------------------------------------------------------------------------------------------------


def test_mpo_validate_reports_each_file(tmp_path, capsys):
    bad = write(tmp_path / "bad.yaml", {**GOOD, "stages": [{"name": "po"}]})
    assert main(["validate", str(CELLS[0]), str(CELLS[1])]) == 0
    assert main(["validate", str(CELLS[0]), str(bad)]) == 2
    out = capsys.readouterr().out
    assert "1 valid, 1 invalid" in out and "bad.yaml: stages.0: objective 'dpo' is two-step" in out


def test_mpo_train_dry_run_prints_the_resolved_recipe(capsys):
    cell = ROOT / "recipes/llm/gemma-7b_dpo-mix-7k_dpo.yaml"
    assert main(["train", str(cell), "stages.1.learning_rate=1e-6", "--dry-run"]) == 0
    out = yaml.safe_load(capsys.readouterr().out)
    assert "base" not in out and out["stages"][1]["learning_rate"] == 1e-6
    assert out["model"]["name_or_path"] == "google/gemma-7b" and out["peft"]["r"] == 128
    assert main(["train", str(cell), "stages.1.learnig_rate=1"]) == 2
    assert "stages.1.learnig_rate: unknown key. Did you mean 'learning_rate'?" in capsys.readouterr().err
