"""``mpo rl RECIPE``: recipes (kind: rl), their errors, and a seconds-long end-to-end run of every check."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mpo.cli import main

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "recipes" / "rl" / "dnpg_smoke.yaml"


def test_shipped_rl_recipes_validate(capsys):
    recipes = sorted(str(p) for p in (ROOT / "recipes" / "rl").glob("*.yaml"))
    assert len(recipes) >= 2
    assert main(["validate", *recipes]) == 0
    assert f"{len(recipes)} valid, 0 invalid" in capsys.readouterr().out


@pytest.mark.parametrize("override,message", [
    ("network.kapa=0.2", "network.kapa: unknown key. Did you mean 'kappa'?"),
    ("network.kappa=1.5", "network.kappa: expected a number in [0, 1]"),
    ("network.gamma=1", "network.gamma: expected a number in (0, 1)"),
    ("network.agents=12", "network.agents: 12 agents"),
    ("network.graph=torus", "network.graph: expected one of 'ring', 'grid', 'edges'"),
    ("network.n_states=two", "network.n_states: expected an integer"),
    ("algorithm.eta=.nan", "algorithm.eta: expected a finite number"),
    ("algorithm.w_radius=.inf", "algorithm.w_radius: expected a finite number"),
    ("algorithm.w_radius=null", "algorithm.w_radius: the sampled runs"),
    ("algorithm.samples=0", "algorithm.samples: expected an integer >= 1"),
    ("algorithm.alphas=[1.0]", "algorithm.alphas: 1 values, but radius 1 is used"),
    ("checks.gap.radii=[0, -1]", "checks.gap.radii.1: expected a radius >= 0"),
    ("checks.scaling.exact_agents=[2, 20]", "checks.scaling.exact_agents.1: 20 agents"),
    ("checks.decay.radii=[]", "checks.decay.radii: expected at least one radius"),
    ("name=../escape", "name: '../escape': use letters"),
    ("method=ampo", "only read with method: dnpg; remove it for method: ampo"),
    ("method=pmd", "method: expected one of 'dnpg', 'ampo'"),
    ("network.edges=[[0, 1]]", "network.edges: only read with graph: edges"),
])
def test_bad_recipes_are_refused_with_the_key(override, message, capsys, tmp_path):
    assert main(["rl", str(SMOKE), override, f"output_dir={tmp_path / 'x'}"]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert str(SMOKE) in err
    assert not (tmp_path / "x").exists()  # refused before any work: no folder


def test_wrong_kind_and_missing_file(tmp_path, capsys):
    bench = ROOT / "recipes" / "mujoco" / "quickstart.yaml"
    assert main(["rl", str(bench)]) == 2
    assert "this command takes a 'rl' recipe" in capsys.readouterr().err
    assert main(["rl", str(tmp_path / "none.yaml")]) == 2
    assert "no such recipe file" in capsys.readouterr().err


def test_grid_and_edges_networks_validate(tmp_path):
    from mpo.rl.dnpg_run import make_network
    from mpo.rl.runner import load_recipe

    r = load_recipe(SMOKE, ["network.graph=grid", "network.rows=2", "network.cols=2", "checks.scaling=null"])
    assert make_network(r.network).graph.name == "grid(2x2)"
    r = load_recipe(SMOKE, ["network.graph=edges", "network.agents=3", "network.edges=[[0, 1], [1, 2]]",
                            "checks.scaling=null", "network.seed=4"])
    assert make_network(r.network).graph.degree.tolist() == [1, 2, 1]


def test_dry_run_prints_the_resolved_recipe(capsys):
    assert main(["rl", str(SMOKE), "network.kappa=0.2", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "kappa: 0.2" in out and "output_dir: runs/rl/dnpg_smoke" in out and "seed: 0" in out


@pytest.mark.slow
def test_smoke_run_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["rl", str(SMOKE), f"output_dir={out}"]) == 0
    printed = capsys.readouterr().out
    for name in ("resolved_recipe.yaml", "run.json", "network.json", "independence.json", "decay.json", "gap.json",
                 "scaling.json", "table.md", "decay.png", "gap.png", "scaling.png", "DONE"):
        assert (out / name).is_file(), name
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Remark 3.1" in printed and "Proposition 4.6" in printed and "Theorem 5.1" in printed
    ind = json.loads((out / "independence.json").read_text())
    assert ind["max_parameter_difference"] < 1e-10
    decay = json.loads((out / "decay.json").read_text())
    assert all(p["q_within_bound"] for p in decay["policies"].values())
    gap = json.loads((out / "gap.json").read_text())
    assert [row["radius"] for row in gap["rows"]] == [0, 1]
    assert all(len(row["sampled_gap"]) == 3 for row in gap["rows"])  # 2 iterations: before each and after the last
    scaling = json.loads((out / "scaling.json").read_text())
    assert {row["method"] for row in scaling["rows"]} == {"decentralized (sampled)", "centralized (exact)",
                                                         "centralized (sampled, matched eps_stat)"}
    run = json.loads((out / "run.json").read_text())
    assert run["seed"] == 0 and "jax" in run["versions"]

    # finished: a rerun returns at once; a different recipe into the same folder is refused
    (out / "gap.json").unlink()
    assert main(["rl", str(SMOKE), f"output_dir={out}"]) == 0
    assert not (out / "gap.json").exists()  # DONE: nothing recomputed
    assert main(["rl", str(SMOKE), f"output_dir={out}", "network.kappa=0.2"]) == 2
    assert "holds a run of a different recipe" in capsys.readouterr().err


@pytest.mark.slow
def test_interrupted_run_resumes_from_its_checks(tmp_path):
    from mpo.rl.runner import load_recipe, run

    out = tmp_path / "run"
    r = load_recipe(SMOKE, [f"output_dir={out}", "checks.scaling=null", "checks.gap.sampled_iterations=0"])
    run(r)
    first = (out / "decay.json").read_text()
    (out / "DONE").unlink()
    (out / "gap.json").unlink()  # as if stopped while the gap check ran
    run(r)
    assert (out / "DONE").exists() and (out / "gap.json").exists()
    assert (out / "decay.json").read_text() == first


def test_rl_cli_import_stays_light():
    code = ("import sys, mpo.cli, mpo.rl.recipe, mpo.rl.networked, mpo.rl.dnpg, mpo.rl.checks; mpo.cli.build_parser(); "
            "print([m for m in ('jax', 'torch', 'matplotlib') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
