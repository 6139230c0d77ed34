"""Learned omega-potentials for tabular PMD (mpo.rl.learned_maps): monotonicity, projection, the
negentropy/l2 initialisations against pmd_jax.run_pmd, vmap over thetas, and an ES smoke run."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpo.es import StrategySpec, member_keys, search
from mpo.rl import learned_maps as lm
from mpo.rl.gridworld import random_config, tabular_model
from mpo.rl.pmd_jax import run_pmd


@pytest.fixture(scope="module")
def grids():
    return [tabular_model(random_config(s, shape=(4, 4), n_objects=1, n_walls=3)) for s in range(3)]


def random_thetas(n, seed=0, scale=1.5):
    rng = np.random.default_rng(seed)
    return lm.theta0("negentropy") + scale * rng.standard_normal((n, lm.n_params()))


def test_phi_is_increasing():
    with jax.enable_x64(True):
        z = jnp.linspace(-5.0, 5.0, 1001)
        wide = jnp.linspace(-200.0, 200.0, 4001)
        for theta in random_thetas(20):
            th = jnp.asarray(theta)
            assert np.all(np.diff(np.asarray(lm.phi(th, z))) > 0)
            assert np.all(np.diff(np.asarray(lm.phi(th, wide))) >= 0)


def test_init_is_the_named_map():
    with jax.enable_x64(True):
        z = jnp.linspace(-10.0, 3.0, 101)
        np.testing.assert_allclose(lm.phi(jnp.asarray(lm.theta0("negentropy")), z), np.exp(z), rtol=1e-14)
        np.testing.assert_allclose(lm.phi(jnp.asarray(lm.theta0("l2")), z), z, atol=1e-11)
        lv = np.asarray(lm.levels(jnp.asarray(lm.theta0("negentropy")), 5))
        # e^z > 0 everywhere: the floor is -Z_MAX (not the -708 where e^z underflows on CPU)
        np.testing.assert_allclose(lv, [-lm.Z_MAX, np.log(0.2), 0.0], atol=1e-12)


def test_projection_is_a_distribution():
    rng = np.random.default_rng(1)
    with jax.enable_x64(True):
        x = jnp.asarray(3.0 * rng.standard_normal((16, 7, 5)))
        pi, lam = jax.jit(jax.vmap(lm.project))(jnp.asarray(random_thetas(16, seed=2)), x)
    assert np.all(np.asarray(pi) >= 0)
    np.testing.assert_allclose(np.asarray(pi).sum(-1), 1.0, atol=1e-10)
    assert lam.shape == (16, 7)


@pytest.mark.parametrize("kind", ["negentropy", "l2"])
def test_init_matches_run_pmd(grids, kind):
    etas = np.full(24, 0.1)
    ours = lm.run_learned(lm.theta0(kind), grids, etas)
    for mdp, v in zip(grids, ours):
        ref = run_pmd(mdp, kind, etas).value
        # measured: 4e-15 (negentropy), 2e-14 (l2) on 5 x 5 grids, T = 64
        np.testing.assert_allclose(v, ref, rtol=0, atol=1e-9)


def test_vmap_over_thetas_equals_one_by_one(grids):
    mdp = grids[0]
    thetas = random_thetas(4, seed=3, scale=0.5)
    etas = np.full(10, 0.1)
    with jax.enable_x64(True):
        args = [jnp.asarray(a, jnp.float64) for a in (mdp.P, mdp.r, mdp.mu, mdp.gamma, etas)]
        batched = jax.vmap(lm.pmd_learned, in_axes=(0, None, None, None, None, None))(jnp.asarray(thetas), *args)
        single = np.stack([lm.pmd_learned(jnp.asarray(t), *args) for t in thetas])
    np.testing.assert_allclose(np.asarray(batched), single, rtol=1e-12, atol=1e-12)
    assert np.all(np.isfinite(single))


@pytest.mark.parametrize("noise", [0.0, 0.3])
def test_antithetic_partners_share_the_mdp_and_the_q_errors(grids, noise):
    spec = StrategySpec("open_es", 8, shaping="pair_rank")
    fit = lm.fitness_fn(grids, np.full(6, 0.1), noise=noise)
    pop = np.tile(random_thetas(4, seed=4, scale=0.3), (2, 1))  # partner i + 4 is member i
    out = fit(pop, member_keys(jax.random.key(0), spec))
    np.testing.assert_array_equal(out[:4], out[4:])


def test_estimated_q_errors_are_the_baselines_errors_for_the_same_seed(grids):
    """With noise, the learned map started at e^z runs exactly pmd_jax's negative-entropy PMD: the same
    seed draws the same Q errors, so learned and baseline rows compare on equal errors."""
    from mpo.rl.pmd_jax import run_pmd_batch

    etas = np.full(6, 0.5)
    learned = lm.run_learned(lm.theta0("negentropy"), grids, etas, noise=0.3, seed=7)
    base = run_pmd_batch(grids, "negentropy", etas, noise=0.3, seed=7).value
    np.testing.assert_allclose(learned, base, rtol=1e-10, atol=1e-12)
    exact = run_pmd_batch(grids, "negentropy", etas).value
    assert np.max(np.abs(base - exact)) > 1e-4  # the errors do change the run


def test_es_smoke_run(grids, tmp_path):
    spec = StrategySpec("open_es", 8, sigma=0.1, learning_rate=0.05, shaping="pair_rank")
    fit = lm.fitness_fn(grids, np.full(6, 0.1))
    res = search(fit, lm.theta0("negentropy"), spec, generations=3, seed=0, folder=tmp_path, show_progress=False)
    lines = (tmp_path / "generations.jsonl").read_text().splitlines()
    assert len(lines) == 3 and all(json.loads(line)["non_finite"] == 0 for line in lines)
    assert res.mean.shape == (lm.n_params(),)


# -- the front end: mpo rl with method: pmd_search ---------------------------------------------------------

PMD_SMOKE = Path(__file__).resolve().parents[1] / "recipes/rl/pmd_search_smoke.yaml"


def test_learned_map_files_round_trip_and_bad_ones_name_themselves(tmp_path):
    from mpo.errors import ConfigError

    th = lm.theta0("l2", hidden=3)
    lm.save_theta(tmp_path / "m.json", th, learned_on="test")
    np.testing.assert_array_equal(lm.load_theta(tmp_path / "m.json"), th)
    (tmp_path / "bad.json").write_text(json.dumps({"format": lm.FORMAT, "theta": [1.0, 2.0, None, 0, 0, 0]}))
    for path, message in [(tmp_path / "none.json", "not found"), (tmp_path / "bad.json", "not every entry is a finite number")]:
        with pytest.raises(ConfigError, match=message):
            lm.load_theta(path)


@pytest.mark.slow
def test_mpo_rl_pmd_search_writes_the_tables_maps_and_resumes(tmp_path, capsys):
    from mpo.cli import main

    out = tmp_path / "run"
    args = ["rl", str(PMD_SMOKE), f"output_dir={out}"]
    assert main(args) == 0
    table = (out / "table.md").read_text()
    for row in ("| learned |", "| negentropy |", "| l2 |", "| V* |", "| eta 0.1 | eta 1 |"):
        assert row in table, row
    held = json.loads((out / "values/held-out.json").read_text())
    learned = np.asarray(held["runs"][0]["values"])
    assert held["runs"][0]["map"] == "learned" and learned.shape == (3, 9)  # 3 configurations, T + 1 values
    # the evaluation is the saved map's: rerun it by hand from the file
    theta = lm.load_theta(out / "search/map.json")
    fam = [tabular_model(random_config(s, shape=(3, 3), n_objects=1, n_walls=1)) for s in (100, 101, 102)]
    np.testing.assert_allclose(lm.run_learned(theta, fam, np.full(8, 0.1)), learned, rtol=1e-12)
    assert np.all(learned[:, -1] <= np.asarray(held["v_star"]) + 1e-9)
    for png in ("values.png", "map.png", "search/fitness.png"):
        assert (out / png).stat().st_size > 0
    assert main(args) == 0 and main([*args, "pmd.eta=0.2"]) == 2  # done; another recipe is refused
    assert "eta" in capsys.readouterr().err
    # the learned map at the other step size too, on the same samples as the baselines there
    at_1 = next(x for x in held["runs"] if x["map"] == "learned" and x["eta"] == 1.0)
    np.testing.assert_allclose(lm.run_learned(theta, fam, np.full(8, 1.0)), at_1["values"], rtol=1e-12)

    # pmd.map_file: the found map evaluated in another setting (here: 12 iterations), no search
    other = tmp_path / "other"
    assert main(["rl", str(PMD_SMOKE), f"output_dir={other}", "pmd.iterations=12",
                 f"pmd.map_file={out / 'search/map.json'}"]) == 0
    again = json.loads((other / "values/held-out.json").read_text())["runs"][0]
    np.testing.assert_allclose(lm.run_learned(theta, fam, np.full(12, 0.1)), again["values"], rtol=1e-12)
    assert not (other / "search/generations.jsonl").exists() and "found elsewhere: no search" in (other / "table.md").read_text()
    assert main(["rl", str(PMD_SMOKE), f"pmd.map_file={out / 'search/map.json'}", "pmd.hidden=4", "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "pmd.map_file" in err and "set pmd.hidden to the map's" in err


@pytest.mark.parametrize("override, message", [
    ("pmd.named=[dens]", "pmd.named.0: unknown configuration 'dens'"),
    ("pmd.test.first_seed=2", "overlap the training seeds"),
    ("pmd.train.n_walls=9", "no room for"),
    ("pmd.baselines=[l3]", "pmd.baselines.0: unknown omega-potential"),
    ("pmd.baseline_etas=[0]", "pmd.baseline_etas.0: expected a number > 0"),
    ("pmd.strategy.shaping=pair_rank pmd.strategy.name=snes", "pair_rank"),
    ("pmd.init=uniform", "pmd.init"),
    ("ampo.seeds=2", "ampo: only read with method: ampo or ampo_search"),
    ("pmd.map_file=nowhere.json", "pmd.map_file: nowhere.json: map file not found"),
    ("pmd.gamma=1.0", "pmd.gamma: expected a number in (0, 1), got 1.0"),  # the key written, not pmd.train
    ("pmd.train.n_objects=0", "pmd.train.n_objects: expected at least 1 object, got 0"),
    ("pmd.test.n_objects=0", "pmd.test.n_objects: expected at least 1 object"),
    ('pmd.baselines=[{"name":"tsallis","q":"high"}]', "pmd.baselines.0: mirror map 'tsallis': parameter 'q' must be a finite"),
])
def test_bad_pmd_search_recipes_are_refused_before_work(override, message, capsys):
    from mpo.cli import main

    assert main(["rl", str(PMD_SMOKE), *override.split(), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert message in err and str(PMD_SMOKE) in err


def test_every_pmd_search_recipe_validates():
    from mpo.cli import main

    for path in sorted(PMD_SMOKE.parent.glob("pmd_search_*.yaml")):
        assert main(["validate", str(path)]) == 0, path
