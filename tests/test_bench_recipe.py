"""Bench recipes (kind: mujoco): validation messages, stage plans, resolved recipes. No jax, no simulation.

The shipped recipes (recipes/mujoco/*.yaml) are not checked here: they name an agent that is not shipped
yet. Recipes are built from dicts whose agents are the shipped ``ant_original`` (found by name in
bench_mujoco/experts/) and a random checkpoint written into a temporary folder.
"""

import copy
import re

import pytest
import yaml

from mpo.errors import ConfigError
from mpo.recipe import dump_yaml


@pytest.fixture(scope="module")
def bad_agent(tmp_path_factory):
    from bench_mujoco.checkpoint import save_checkpoint
    from bench_mujoco.policy import PolicyConfig, init_params

    config = PolicyConfig(obs_size=27, action_size=8)
    return save_checkpoint(tmp_path_factory.mktemp("agents") / "bad", init_params(config, seed=3), config,
                           {"label": "bad"})


@pytest.fixture
def base(bad_agent):
    return {
        "kind": "mujoco",
        "task": "tla",
        "agents": {"good": "ant_original", "bad": str(bad_agent)},
        "settings": [{"name": "base", "kind": "base"}, {"name": "noisy", "kind": "noisy", "flip": 0.3}],
        "objectives": [{"label": "SFT", "name": "sft"}, {"label": "DPO", "name": "dpo", "params": {"beta": 0.1}},
                       {"label": "CPO", "name": "cpo"}],
    }


def _build(data, source="r.yaml"):
    from bench_mujoco.recipe import recipe_from_dict

    return recipe_from_dict(data, source)


def _plan(recipe, i, setting="base"):
    return [(obj.name, epochs) for obj, epochs, _ in recipe.plan(i, setting)]


def test_a_minimal_recipe_gets_the_thesis_defaults(base, bad_agent):
    from bench_mujoco.recipe import EXPERTS_DIR

    r = _build(base)
    assert r.agents.good == str((EXPERTS_DIR / "ant_original").resolve()) and r.agents.bad == str(bad_agent)
    assert (r.training.epochs, r.training.sft_epochs, r.training.minibatch_size) == (12, 10, 2)
    assert (r.training.learning_rate, r.training.max_grad_norm, r.training.init) == (1e-3, 1.3, "bad")
    assert (r.dataset.rows, r.dataset.trajectory_length, r.dataset.judge_temperature) == (1280, 1000, 10.0)
    assert r.settings[1].flip == 0.3 and r.settings[0].flip == 0.0
    assert r.name is None and r.output_dir is None


def _set(data, path, value):
    """data with the dotted ``path`` set (list items by index); a value of DELETE removes the key."""
    node = data
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
    last = parts[-1]
    if value is DELETE:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


DELETE = object()

ERRORS = [
    ("trainig", {"epochs": 3}, ["r.yaml: trainig: unknown key. Did you mean 'training'?"]),
    ("training.learnig_rate", 0.1, ["training.learnig_rate: unknown key. Did you mean 'learning_rate'?"]),
    ("settings.1.flip", 1.5, ["r.yaml: settings.1: flip:", "(0, 1)", "1.5"]),
    ("settings.1.flip", DELETE, ["settings.1: flip:", "noisy setting needs a flip probability"]),
    ("settings.0.flip", 0.2, ["settings.0: flip:", "only noisy settings flip labels", "'base'"]),
    ("settings.1.kind", "noisyy", ["settings.1.kind: expected one of", "Did you mean 'noisy'?"]),
    ("settings.1.name", "base", ["settings.1.name:", "'base' is used twice"]),
    ("settings.1.name", "a/b", ["settings.1: name:", "names a folder"]),
    ("settings", [], ["r.yaml: settings: expected at least one setting"]),
    ("objectives.2.label", "DPO", ["objectives.2.label:", "'DPO' is used twice"]),
    ("objectives.2.label", "..", ["r.yaml: objectives.2.label: '..': a label needs a letter or digit"]),
    ("objectives.2.label", " (*) ", ["objectives.2.label:", "names the row's cell folder"]),
    ("objectives.1.name", "dpoo", ["objectives.1.name:", "unknown objective 'dpoo'", "Did you mean 'dpo'?"]),
    ("objectives.1.params", {"betta": 0.1}, ["objectives.1.params:", "no hyper-parameter 'betta'",
                                             "Did you mean 'beta'?"]),
    ("objectives.1.params", {"beta": -1.0}, ["objectives.1.params:", "'beta'", "must be > 0"]),
    ("objectives.1.setting_params", {"nosy": {"beta": 0.2}},
     ["objectives.1.setting_params.nosy:", "no such setting", "Did you mean 'noisy'?"]),
    ("objectives.1.setting_params", {"noisy": {"beta": 0.0}}, ["objectives.1.setting_params.noisy:", "must be > 0"]),
    ("objectives.1.stages", [{"objective": "sftt", "epochs": 2}, {"objective": "self", "epochs": 1}],
     ["objectives.1.stages.0.objective:", "Did you mean 'sft'?", "(or 'self')"]),
    ("objectives.1.stages", [{"objective": "self", "epochs": 0}], ["objectives.1.stages.0: epochs:"]),
    ("objectives.0.file", "x.json", ["objectives.0:", "exactly one of 'name'"]),
    ("objectives", [], ["r.yaml: objectives: expected at least one objective"]),
    ("agents.good", "no_such_agent", ["r.yaml: agents.good:", "no checkpoint folder 'no_such_agent'",
                                      "mpo bench experts"]),
    ("agents.bad", DELETE, ["agents.bad: required key is missing"]),
    ("dataset.rows", 1, ["dataset: rows: expected an integer >= 2"]),
    ("dataset.judge_temperature", -1.0, ["dataset: judge_temperature:"]),
    ("training.init", "rand", ["training.init: expected one of 'bad', 'random'", "Did you mean 'random'?"]),
    ("training.epochs", 10, ["training: sft_epochs: expected 0 <= sft_epochs < epochs (10), got 10"]),
    ("training.agents", 0, ["training: agents: expected a positive integer"]),
    ("task", "tlaa", ["task: expected one of 'tla', 'hopper'", "Did you mean 'tla'?"]),
    ("task_params", {"leg_penalti": 2.0}, ["r.yaml: task_params:", "Did you mean 'leg_penalty'?"]),
    ("kind", "llm", ["kind: expected one of 'mujoco'"]),
]


@pytest.mark.parametrize("path,value,messages", ERRORS, ids=[f"{p}={v!r}"[:40] for p, v, _ in ERRORS])
def test_errors_name_the_key_and_suggest_the_nearest(base, path, value, messages):
    data = _set(copy.deepcopy(base), path, value)
    with pytest.raises(ConfigError) as e:
        _build(data)
    for m in messages:
        assert m in str(e.value), f"{m!r} not in {str(e.value)!r}"


def test_fewer_rows_than_a_minibatch_is_an_error(base):
    data = {**base, "dataset": {"rows": 3}, "training": {"minibatch_size": 4}}
    msg = "r.yaml: dataset.rows: 3 rows is fewer than one minibatch (training.minibatch_size = 4)"
    with pytest.raises(ConfigError, match=re.escape(msg)):
        _build(data)
    data["dataset"]["rows"] = 4
    assert _build(data).dataset.rows == 4


def test_random_initialisation_needs_a_first_stage_without_a_reference(base):
    data = {**base, "training": {"init": "random"}}
    # default plans: DPO gets an SFT stage first, which is fine
    assert _plan(_build(data), 1) == [("sft", 10), ("dpo", 2)]
    only = {"label": "DPO only", "name": "dpo", "stages": [{"objective": "self", "epochs": 3}]}
    data["objectives"] = [*base["objectives"], only]
    with pytest.raises(ConfigError) as e:
        _build(data)
    assert re.search(r"r\.yaml: objectives\.3: 'dpo' needs a reference policy", str(e.value))
    assert "SFT stage first" in str(e.value)
    # a reference objective later in an explicit plan is fine
    data["objectives"][3]["stages"] = [{"objective": "sft", "epochs": 2}, {"objective": "self", "epochs": 3}]
    assert _plan(_build(data), 3) == [("sft", 2), ("dpo", 3)]
    # and with sft_epochs 0 a two-step objective would start with itself: refused
    data = {**base, "training": {"init": "random", "sft_epochs": 0}}
    with pytest.raises(ConfigError, match=r"objectives\.1: 'dpo' needs a reference"):
        _build(data)
    # the same plan from the bad agent is fine: its reference is the starting policy
    data["training"]["init"] = "bad"
    assert _plan(_build(data), 1) == [("dpo", 12)]


# -- stage plans ------------------------------------------------------------------------------------------------


def test_default_stage_plans(base):
    r = _build(base)
    assert _plan(r, 0) == [("sft", 12)]
    assert _plan(r, 1) == [("sft", 10), ("dpo", 2)]
    assert _plan(r, 2) == [("cpo", 12)]
    assert r.plan(1, "base")[1][0].params["beta"] == 0.1
    r = _build({**base, "training": {"epochs": 5, "sft_epochs": 3}})
    assert _plan(r, 1) == [("sft", 3), ("dpo", 2)] and _plan(r, 2) == [("cpo", 5)]


def test_explicit_stages_with_self(base):
    data = copy.deepcopy(base)
    data["objectives"][1]["stages"] = [{"objective": "sft", "epochs": 4}, {"objective": "self", "epochs": 1},
                                       {"objective": "ipo", "epochs": 2}]
    data["objectives"][1]["params"] = {"beta": 0.7}
    r = _build(data)
    assert _plan(r, 1) == [("sft", 4), ("dpo", 1), ("ipo", 2)]
    stages = r.plan(1, "noisy")
    assert stages[1][0].params["beta"] == 0.7  # 'self' is the entry's own objective, with its parameters
    assert stages[2][0].params["tau"] == 0.1  # another named objective: its defaults


def test_setting_params_override_in_that_setting_only(base):
    data = copy.deepcopy(base)
    data["objectives"][1]["setting_params"] = {"noisy": {"beta": 0.5}}
    r = _build(data)
    assert r.objective(1, "base").params["beta"] == 0.1
    assert r.objective(1, "noisy").params["beta"] == 0.5
    assert r.plan(1, "noisy")[1][0].params["beta"] == 0.5 and r.plan(1, "base")[1][0].params["beta"] == 0.1
    assert r.objective(2, "noisy").params == r.objective(2, "base").params  # other entries untouched


# -- resolved recipes -----------------------------------------------------------------------------------------------


def test_the_plan_is_built_once_and_read_by_every_reader(base, monkeypatch):
    """Validation builds each cell's objective once; resolved() and the runner read those objects."""
    from bench_mujoco import recipe as bench_recipe
    from mpo import recipe as core

    built = []
    real = core.objective_from_spec
    monkeypatch.setattr(core, "objective_from_spec", lambda *a, **k: built.append(a) or real(*a, **k))
    r = _build(copy.deepcopy(base))
    assert len(r.settings) > 1
    n_cells = len(r.settings) * len(r.objectives)
    assert len(built) == n_cells and len(r.cells()) == n_cells
    rr = bench_recipe.resolved(r, "recipes/mujoco/x.yaml")
    assert [c.stages for c in rr.cells()] == [c.stages for c in r.cells()]
    assert all(a.objective is b.objective for a, b in zip(rr.cells(), r.cells()))
    assert rr.plan(1, "noisy")[-1].objective is r.objective(1, "noisy")
    assert len(built) == n_cells  # nothing rebuilt


def test_resolved_spells_out_plans_and_defaults(base):
    from bench_mujoco.recipe import RowStageSpec as StageSpec, resolved

    data = copy.deepcopy(base)
    data["objectives"].append({"label": "IPO", "name": "ipo", "stages": [{"objective": "self", "epochs": 5}]})
    r = _build(data)
    rr = resolved(r, "recipes/mujoco/my_run.yaml")
    assert rr.name == "my_run" and rr.output_dir == "runs/bench/my_run"
    assert rr.objectives[0].stages == [StageSpec("self", 12, 1e-3)]
    assert rr.objectives[1].stages == [StageSpec("sft", 10, 1e-3), StageSpec("self", 2, 1e-3)]
    assert rr.objectives[2].stages == [StageSpec("self", 12, 1e-3)]
    assert rr.objectives[3].stages == [StageSpec("self", 5)]  # explicit plans are kept
    assert r.objectives[1].stages is None and r.name is None  # the original is not changed
    # the plans mean the same stages
    for i in range(4):
        assert _plan(rr, i) == _plan(r, i)
    named = resolved(_build({**base, "name": "x", "output_dir": "/tmp/somewhere"}), "a.yaml")
    assert (named.name, named.output_dir) == ("x", "/tmp/somewhere")
    assert resolved(r).name == "bench"


def test_a_resolved_recipe_round_trips_through_yaml(base):
    from bench_mujoco.recipe import resolved

    data = copy.deepcopy(base)
    data["objectives"][1]["setting_params"] = {"noisy": {"beta": 0.5}}
    data["objectives"].append({"label": "ORPO", "name": "orpo", "params": {"lam": 0.1, "squash_density": True}})
    data.update(description="round trip", seed=3, dataset={"rows": 64, "trajectory_length": 50},
                training={"learning_rate": 2e-4, "agents": 3}, evaluation={"episodes": 4})
    text = dump_yaml(resolved(_build(data), "rt.yaml"))
    assert "stages:" in text and "objective: self" in text
    again = _build(yaml.safe_load(text), "rt.yaml")
    assert dump_yaml(again) == text
    assert dump_yaml(resolved(again, "rt.yaml")) == text  # resolving twice changes nothing
    assert again.training.learning_rate == 2e-4 and again.objective(1, "noisy").params["beta"] == 0.5


def test_validate_file_reads_a_mujoco_recipe(tmp_path, base, bad_agent):
    import shutil

    from bench_mujoco.recipe import BenchRecipe
    from mpo import recipe as mr
    from mpo.cli import main

    # a relative agent folder is found beside the recipe
    shutil.copytree(bad_agent, tmp_path / "bench_test_bad_agent")
    data = {**base, "agents": {"good": "ant_original", "bad": "bench_test_bad_agent"}}
    path = tmp_path / "bench.yaml"
    path.write_text(yaml.safe_dump(data))
    r = mr.validate_file(path)
    assert isinstance(r, BenchRecipe) and r.agents.bad == str((tmp_path / "bench_test_bad_agent").resolve())
    r = mr.validate_file(path, ["training.agents=7", "settings.1.flip=0.1"])
    assert r.training.agents == 7 and r.settings[1].flip == 0.1
    with pytest.raises(ConfigError, match=re.escape(f"{path}: settings.1: flip:")):
        mr.validate_file(path, ["settings.1.flip=2"])
    assert main(["validate", str(path)]) == 0
    (tmp_path / "typo.yaml").write_text(yaml.safe_dump({**data, "objectivs": []}))
    with pytest.raises(ConfigError, match=r"typo\.yaml: objectivs: unknown key\. Did you mean 'objectives'\?"):
        mr.validate_file(tmp_path / "typo.yaml")


def test_labels_that_share_a_cell_folder_are_an_error(base):
    data = copy.deepcopy(base)
    data["objectives"].append({"label": "DPO (a)", "name": "dpo"})
    data["objectives"].append({"label": "DPO [a]", "name": "dpo"})
    with pytest.raises(ConfigError, match=r"objectives\.\d\.label: .*cell folder 'DPO-a'"):
        _build(data)


def test_a_stage_can_have_its_own_learning_rate(base):
    data = copy.deepcopy(base)
    data["objectives"][1]["stages"] = [{"objective": "sft", "epochs": 10}, {"objective": "self", "epochs": 2,
                                                                            "learning_rate": 1e-4}]
    r = _build(data)
    assert [(o.name, ep, lr) for o, ep, lr in r.plan(1, "base")] == [("sft", 10, 1e-3), ("dpo", 2, 1e-4)]
    data["objectives"][1]["stages"][1]["learning_rate"] = 0.0
    with pytest.raises(ConfigError, match=r"objectives\.1\.stages\.1.*learning_rate"):
        _build(data)
