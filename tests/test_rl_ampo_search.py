"""Chapter 4's learned maps for AMPO: the piecewise-linear phi_psi (mpo.rl.piecewise_map) checked by hand
and through the projection, AMPO taking a traced psi, the search (mpo.rl.ampo_search through mpo.es)
resuming where it stopped, map files refused when bad, and the whole `mpo rl` command."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mpo.cli import main
from mpo.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "recipes/rl/ampo_search_smoke.yaml"


def test_phi_psi_passes_through_its_knots_and_saturates():
    from mpo.rl.piecewise_map import PiecewiseLinearPotential

    psi = np.array([2.0, 0.5, 1.0, 0.25])
    pot = PiecewiseLinearPotential(psi)
    knots = np.concatenate([[0.0], np.cumsum(psi)])
    np.testing.assert_allclose(pot.phi(knots), np.arange(5) / 4, atol=1e-15)  # phi(c_j) = j / n
    np.testing.assert_allclose(pot.phi(np.array([-3.0, -1e-9, 10.0])), [0.0, 0.0, 1.0])
    # linear inside a piece: halfway between c_1 = 2 and c_2 = 2.5 is 1/4 + 1/8
    assert float(pot.phi(np.array(2.25))) == pytest.approx(0.375, abs=1e-15)
    p = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(pot.phi(pot.phi_inv(p)), p, atol=1e-14)
    assert np.all(np.diff(pot.phi(np.linspace(-1, 5, 1001))) >= 0)
    assert pot.phi_inv_zero == 0.0 and pot.exact_zeros


def test_the_thesis_start_is_the_negative_entropy_at_the_knots():
    from mpo.rl.piecewise_map import PiecewiseLinearPotential, initial_psi

    n = 16
    pot = PiecewiseLinearPotential(initial_psi(n))
    j = np.arange(1, n + 1)
    # c_j = 3 log 10 + log j = log(j / n) + log(1000 n): log p up to a constant
    np.testing.assert_allclose(pot.phi_inv(j / n), np.log(j / n) + math.log(1000 * n), rtol=1e-13)
    np.testing.assert_allclose(initial_psi(4, scale=2.0), 2.0 * initial_psi(4))


def _brute_lambda(x, pot):
    """lambda with sum_a phi(x_a + lambda) = 1 by a dense bracketing search in float64 (independent of bisection)."""
    from scipy.optimize import brentq

    return brentq(lambda lam: float(np.sum(pot.phi(x + lam))) - 1.0, -50.0 - x.max(), 50.0 - x.min(), xtol=1e-14)


def test_projection_onto_phi_psi_matches_an_independent_root_and_kkt():
    from mpo.rl.piecewise_map import PiecewiseLinearPotential
    from mpo.rl.projections import project

    rng = np.random.default_rng(0)
    pot = PiecewiseLinearPotential(rng.uniform(0.1, 2.0, size=6))
    x = rng.normal(scale=3.0, size=(40, 4))
    out = project(x, pot)
    np.testing.assert_allclose(out.pi.sum(-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(out.pi, pot.phi(x + out.lam[:, None]), atol=0)  # pi = phi(x + lambda) exactly
    for row, lam, pi in zip(x, out.lam, out.pi):
        # lambda is unique only where some action sits strictly inside a piece; compare the policies
        np.testing.assert_allclose(pi, pot.phi(row + _brute_lambda(row, pot)), atol=1e-10)
    assert np.any(out.pi == 0.0) and np.all(np.isneginf(out.log_pi[out.pi == 0.0]))  # exact zeros, -inf logits


def test_a_traced_psi_projects_as_a_fixed_one():
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    from mpo.rl.piecewise_map import PiecewiseLinearPotential, initial_psi
    from mpo.rl.projections import project

    rng = np.random.default_rng(1)
    psis = np.stack([initial_psi(8), rng.uniform(0.2, 1.5, size=8)]).astype(np.float32)
    x = rng.normal(size=(5, 3)).astype(np.float32)
    batched = jax.jit(jax.vmap(lambda psi: project(jnp.asarray(x), PiecewiseLinearPotential(psi)).pi))(psis)
    for psi, pi in zip(psis, np.asarray(batched)):
        np.testing.assert_allclose(pi, np.asarray(project(x, PiecewiseLinearPotential(psi)).pi), atol=2e-6)


@pytest.mark.parametrize("spec, message", [
    ({"name": "piecewise_linear", "psi": [1.0, -0.5]}, "finite numbers > 0"),
    ({"name": "piecewise_linear", "psi": [1.0]}, "at least 2"),
    ({"name": "piecewise_linear", "pieces": 1}, "pieces: expected an integer >= 2"),
    ({"name": "piecewise_linear", "psi": [1.0, 2.0], "pieces": 2}, "not both"),
    ({"name": "piecewise_linear", "knots": 3}, "unknown parameter"),
    ({"file": "/nonexistent/map.json"}, "mirror-map file not found"),
])
def test_bad_piecewise_maps_are_refused(spec, message):
    from mpo.rl.projections import as_potential

    with pytest.raises(ConfigError, match=message):
        as_potential(spec)


def test_map_files_round_trip_and_bad_files_name_themselves(tmp_path):
    from mpo.rl.piecewise_map import load_map, save_map
    from mpo.rl.projections import as_potential

    path = save_map(tmp_path / "m.json", [0.5, 1.5, 2.0], learned_on="CartPole-v1")
    np.testing.assert_array_equal(as_potential({"file": str(path)}).psi, [0.5, 1.5, 2.0])
    assert json.loads(path.read_text())["learned_on"] == "CartPole-v1"
    for name, text, message in [("a.json", "{not json", "not a JSON map file"),
                                ("b.json", json.dumps({"psi": [1, 2]}), "format"),
                                ("c.json", json.dumps({"format": "mpo.rl.piecewise_linear/1", "psi": [1, None]}),
                                 "not every entry is a finite number")]:
        (tmp_path / name).write_text(text)
        with pytest.raises(ConfigError, match=f"{name}.*{message}|{message}"):
            load_map(tmp_path / name)
    with pytest.raises(ConfigError, match="not found"):
        load_map(tmp_path)  # a directory


def _smoke_recipe(**search):
    from mpo.rl.runner import load_recipe

    r = load_recipe(SMOKE)
    return dataclasses.replace(r, search=dataclasses.replace(r.search, **search))


def test_ampo_takes_a_traced_psi_and_members_share_their_seeds():
    jax = pytest.importorskip("jax")
    pytest.importorskip("gymnax")
    from mpo.rl.ampo import make_train
    from mpo.rl.ampo_search import make_fitness
    from mpo.rl.piecewise_map import theta_of
    from mpo.rl.recipe import search_config

    r = _smoke_recipe()
    cfg = search_config(r.ampo, r.search, "CartPole-v1")
    psi0 = cfg.potential().psi
    key = jax.random.key(3)
    direct = jax.jit(make_train(cfg))(key)["episode_return"]
    traced = jax.jit(make_train(cfg))(key, np.asarray(psi0, np.float32))["episode_return"]
    np.testing.assert_array_equal(np.asarray(direct), np.asarray(traced))
    theta = theta_of(psi0)
    population = np.stack([theta, theta, theta + 1.0, theta]).astype(np.float32)
    fit = np.asarray(make_fitness(cfg, 2, 0.5)(population, jax.random.split(jax.random.key(0), 4)))
    assert fit.shape == (4,) and fit[0] == fit[1] == fit[3]  # common random numbers: equal maps, equal fitness


@pytest.mark.slow
def test_a_stopped_search_resumes_where_an_uninterrupted_one_ends(tmp_path):
    pytest.importorskip("gymnax")
    from mpo.rl.ampo_search import search_map

    whole, _ = search_map(_smoke_recipe(generations=3), "CartPole-v1", tmp_path / "whole")
    search_map(_smoke_recipe(generations=1), "CartPole-v1", tmp_path / "parts")
    resumed, stats = search_map(_smoke_recipe(generations=3), "CartPole-v1", tmp_path / "parts")
    np.testing.assert_array_equal(whole, resumed)
    want = [json.loads(x) for x in (tmp_path / "whole/generations.jsonl").read_text().splitlines()]
    assert [{k: v for k, v in g.items() if k != "wall_s"} for g in stats] == \
           [{k: v for k, v in g.items() if k != "wall_s"} for g in want]
    assert json.loads((tmp_path / "parts/current_map.json").read_text())["generation"] == 3


@pytest.mark.slow
def test_mpo_rl_ampo_search_writes_maps_table_plots_and_resumes(tmp_path, capsys):
    pytest.importorskip("gymnax")
    out = tmp_path / "run"
    args = ["rl", str(SMOKE), f"output_dir={out}"]
    assert main(args) == 0
    table = (out / "table.md").read_text()
    assert "| learned-CartPole-v1 | ampo | phi_psi (CartPole-v1/map.json) | 0.9 |" in table
    assert "| negentropy | ampo | negentropy | 0.9 |" in table and "**Searches** (sep_cma_es, population 4" in table
    found = json.loads((out / "search/CartPole-v1/map.json").read_text())
    assert found["learned_on"] == "CartPole-v1" and len(found["psi"]) == 4 and found["generations"] == 2
    assert len((out / "search/CartPole-v1/generations.jsonl").read_text().splitlines()) == 2
    curve = json.loads((out / "curves/CartPole-v1/learned-CartPole-v1.json").read_text())
    assert curve["mirror_map"] == {"file": str(out / "search/CartPole-v1/map.json")}
    for png in ("maps.png", "figure1_CartPole-v1.png", "search/CartPole-v1/fitness.png"):
        assert (out / png).stat().st_size > 0
    assert (out / "DONE").is_file()
    assert main(args) == 0  # finished: returns at once
    assert main([*args, "search.generations=3"]) == 2  # another recipe into the same folder is refused
    assert "generations" in capsys.readouterr().err


@pytest.mark.parametrize("override, message", [
    ("search.piece=4", "search.piece: unknown key"),
    ("search.pieces=1", "search.pieces: expected an integer >= 2"),
    ("search.envs=[CartPol-v1]", "not a gymnax environment"),
    ("search.settings.eta=2", "search.settings.eta: not an AMPOConfig setting"),
    ("search.settings.num_minibatches=3", "num_minibatches (3) must divide"),
    ("search.strategy.name=cma", "search.strategy.name"),
    ("search.strategy.population=1", "population"),
    ("ampo.rows.0.name=learned-CartPole-v1", "also an ampo.rows name"),
    ("method=ampo", "search: only read with method: ampo_search"),
])
def test_bad_search_recipes_are_refused_before_work(override, message, capsys):
    pytest.importorskip("gymnax")
    assert main(["rl", str(SMOKE), override, "--dry-run"]) == 2
    assert message in capsys.readouterr().err


def test_every_search_recipe_validates():
    pytest.importorskip("gymnax")
    for path in sorted((ROOT / "recipes/rl").glob("ampo_search_*.yaml")):
        assert main(["validate", str(path)]) == 0, path


def test_a_map_file_in_a_row_is_found_beside_the_recipe_and_recorded_absolute(tmp_path, monkeypatch, capsys):
    pytest.importorskip("gymnax")
    from mpo.rl.piecewise_map import save_map
    from mpo.rl.runner import load_recipe

    (tmp_path / "recipes").mkdir()
    save_map(tmp_path / "recipes" / "m.json", [1.0, 2.0, 3.0])
    recipe = tmp_path / "recipes" / "r.yaml"
    recipe.write_text((ROOT / "recipes/rl/ampo_smoke.yaml").read_text())
    monkeypatch.chdir(tmp_path)  # not the recipe's folder
    r = load_recipe(recipe, ["ampo.rows=[{name: found, mirror_map: {file: m.json}}]"])
    assert r.ampo.rows[0].mirror_map == {"file": str((tmp_path / "recipes" / "m.json").resolve())}
    assert main(["rl", str(recipe), "ampo.rows=[{name: lost, mirror_map: {file: nowhere.json}}]", "--dry-run"]) == 2
    assert "ampo.rows.0.mirror_map.file: nowhere.json: mirror-map file not found" in capsys.readouterr().err
