"""The shipped bench recipes validate, resolve their stage plans and point at shipped agents."""

from pathlib import Path

import pytest

from mpo.recipe import validate_file

RECIPES = sorted((Path(__file__).resolve().parents[1] / "recipes" / "mujoco").glob("*.yaml"))


def test_there_are_bench_recipes():
    names = {p.stem for p in RECIPES}
    assert {"quickstart", "tla_table1", "tla_table4", "hopper_table5"} <= names


@pytest.mark.parametrize("path", RECIPES, ids=lambda p: p.stem)
def test_recipe_validates(path):
    from bench_mujoco.recipe import resolved

    r = validate_file(path)
    assert r.kind == "mujoco"
    for folder in (r.agents.good, r.agents.bad):
        assert (Path(folder) / "policy.safetensors").is_file() and (Path(folder) / "manifest.json").is_file()
    res = resolved(r, str(path))
    assert all(o.stages for o in res.objectives)
    for i, o in enumerate(r.objectives):
        plan = [(obj, ep) for obj, ep, _ in r.plan(i, r.settings[0].name)]
        assert sum(ep for _, ep in plan) == r.training.epochs
        if plan[-1][0].two_step and plan[-1][0].name != "sft":
            assert plan[0][0].name == "sft" and plan[0][1] == r.training.sft_epochs


def test_paper_scale_recipes_have_paper_settings():
    from bench_mujoco.recipe import recipe_from_dict  # noqa: F401  (import check)

    by = {p.stem: validate_file(p) for p in RECIPES}
    for name in ("tla_table1", "tla_table4"):
        r = by[name]
        assert (r.dataset.rows, r.dataset.trajectory_length, r.training.agents, r.evaluation.episodes) == (1280, 1000, 25, 100)
        assert (r.training.epochs, r.training.sft_epochs, r.training.minibatch_size) == (12, 10, 2)
        assert (r.training.learning_rate, r.training.max_grad_norm, r.training.init) == (1e-3, 1.3, "bad")
    assert [s.name for s in by["tla_table1"].settings] == ["base", "mixed", "noisy-0.1", "noisy-0.3"]
    assert [s.flip for s in by["tla_table4"].settings] == [0.0, 0.1, 0.2, 0.3]
    assert {"KTO", "f-DPO (Jensen-Shannon)"} <= {o.label for o in by["tla_table4"].objectives}
    h = by["hopper_table5"]
    assert (h.task, h.dataset.rows, h.training.init) == ("hopper", 5120, "random")
    assert [s.kind for s in h.settings] == ["base", "mixed", "noisy"]
    q = by["quickstart"]
    assert {"SFT", "DPO", "IPO", "CPO", "ORPO", "SimPO"} <= {o.label for o in q.objectives}
    assert any(o.name == "ta_mpo" for o in q.objectives) and q.task == "tla"
