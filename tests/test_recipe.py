"""The recipe machinery: unknown keys, wrong types and overrides fail early, naming file and key."""

from dataclasses import dataclass, field
from typing import Literal

import pytest

from mpo.errors import ConfigError
from mpo.recipe import apply_overrides, build, dump_yaml, to_dict


@dataclass
class Stage:
    name: str
    epochs: float = 1.0
    learning_rate: float = 1e-5


@dataclass
class Schema:
    kind: Literal["toy"]
    seed: int = 0
    objective: dict = field(default_factory=dict)
    stages: list[Stage] = field(default_factory=list)
    note: str | None = None


GOOD = {"kind": "toy", "seed": 3, "stages": [{"name": "sft", "epochs": 2}, {"name": "po", "learning_rate": 5e-7}]}


def test_build_and_round_trip():
    r = build(Schema, GOOD, "r.yaml")
    assert r.stages[1].learning_rate == 5e-7 and r.stages[0].epochs == 2.0
    assert to_dict(r)["stages"][0] == {"name": "sft", "epochs": 2.0, "learning_rate": 1e-5}
    assert "learning_rate: 5.0e-07" in dump_yaml(r)


@pytest.mark.parametrize("data,message", [
    ({**GOOD, "sed": 1}, "r.yaml: sed: unknown key. Did you mean 'seed'?"),
    ({**GOOD, "stages": [{"name": "sft", "learnig_rate": 1.0}]}, "stages.0.learnig_rate: unknown key. Did you mean 'learning_rate'?"),
    ({**GOOD, "seed": "3"}, "seed: expected an integer, got '3'"),
    ({**GOOD, "seed": True}, "seed: expected an integer"),
    ({**GOOD, "seed": -1}, "r.yaml: seed: expected an integer >= 0, got -1"),
    ({**GOOD, "kind": "toyy"}, "kind: expected one of 'toy', got 'toyy'. Did you mean 'toy'?"),
    ({**GOOD, "stages": {"name": "x"}}, "stages: expected a list of a mapping (Stage)"),
    ({"seed": 1}, "kind: required key is missing"),
    ({**GOOD, "stages": [{"epochs": 1}]}, "stages.0.name: required key is missing"),
])
def test_errors_name_file_and_key(data, message):
    with pytest.raises(ConfigError) as e:
        build(Schema, data, "r.yaml")
    assert message in str(e.value)


def test_overrides():
    d = apply_overrides(GOOD, ["seed=7", "stages.1.learning_rate=1e-6", "objective.beta=0.05", "note=hello"])
    r = build(Schema, d, "r.yaml")
    assert (r.seed, r.stages[1].learning_rate, r.objective, r.note) == (7, 1e-6, {"beta": 0.05}, "hello")
    assert GOOD["seed"] == 3  # the input is not modified
    with pytest.raises(ConfigError, match="expected a list index below 2"):
        apply_overrides(GOOD, ["stages.5.epochs=1"])
    with pytest.raises(ConfigError, match="is not key.sub=value"):
        apply_overrides(GOOD, ["seed"])
    with pytest.raises(ConfigError, match="sed: unknown key"):
        build(Schema, apply_overrides(GOOD, ["sed=1"]), "r.yaml")


def test_duplicate_keys_are_an_error(tmp_path):
    from mpo.recipe import read_yaml

    p = tmp_path / "dup.yaml"
    p.write_text("kind: mujoco\nobjectives: []\nseed: 1\nobjectives: [{label: a}]\n")
    with pytest.raises(ConfigError, match=r"dup.yaml.*'objectives' appears twice"):
        read_yaml(p)
    p.write_text("a: {b: 1, c: 2}\nd: 1e-3\n")
    assert read_yaml(p) == {"a": {"b": 1, "c": 2}, "d": 0.001}


@pytest.mark.parametrize("recipe,key", [
    ("recipes/mujoco/quickstart.yaml", "seed"), ("recipes/mujoco/quickstart.yaml", "dataset.seed"),
    ("recipes/discover/toy.yaml", "comparison.seed"), ("recipes/rl/ampo_smoke.yaml", "seed"), ("recipes/llm/smollm2/dpo.yaml", "seed"),
])
def test_a_negative_seed_in_a_shipped_recipe_exits_2_naming_the_key(recipe, key, capsys):
    """What a user typing seed=-1 meets in every front end: exit 2 and the key, never a traceback."""
    from pathlib import Path

    from mpo.cli import main

    root = Path(__file__).resolve().parents[1]
    assert main(["validate", str(root / recipe), "--set", f"{key}=-1"]) == 2
    out = capsys.readouterr()
    assert f"{Path(recipe).name}: {key}: expected an integer >= 0, got -1" in out.out + out.err
