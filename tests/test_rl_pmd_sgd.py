"""Chapter 4's Grid-World PMD by SGD with GAE (mpo.rl.pmd_sgd): the Bregman surrogate's gradient against
D_h's, the learned phi^-1 network's start against the named maps, monotone phi^-1, Theorem 2.2's
quantities recorded, the ES fitness's shared draws, and `mpo rl` with estimator gae end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from mpo.rl import pmd_sgd as ps  # noqa: E402
from mpo.rl.gridworld import random_config, tabular_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMALL = ps.SGDPMDConfig(iterations=6, num_envs=8, num_steps=8, epochs=3)


@pytest.fixture(scope="module")
def grids():
    return [tabular_model(random_config(s, shape=(3, 3), n_objects=1, n_walls=1)) for s in range(3)]


@pytest.mark.parametrize("name", ["negentropy", "l2", {"name": "tsallis", "q": 1.5}])
def test_the_bregman_surrogate_has_the_gradient_of_d_h(name, jax_x64):
    """d/dtheta <stopgrad(phi^-1(pi)) - phi^-1(q), pi> = d/dtheta D_h(pi_theta, q), D_h from the map's h."""
    from mpo.rl.projections import as_potential, bregman_divergence

    pot = as_potential(name)
    phi_inv = ps.named_phi_inv(name)
    q = jnp.asarray([0.2, 0.5, 0.3])
    theta = jnp.asarray([0.3, -0.4, 1.1])

    def surrogate(t):
        lp = jax.nn.log_softmax(t)
        p = jnp.exp(lp)
        return jnp.sum((jax.lax.stop_gradient(phi_inv(p, lp)) - phi_inv(q, jnp.log(q))) * p)

    exact = jax.grad(lambda t: bregman_divergence(jax.nn.softmax(t), q, pot))(theta)
    np.testing.assert_allclose(np.asarray(jax.grad(surrogate)(theta)), np.asarray(exact), rtol=1e-9, atol=1e-12)


def test_the_learned_network_starts_at_the_named_maps_and_is_monotone(jax_x64):
    p = jnp.linspace(1e-4, 1.0, 200)
    for kind, want in (("negentropy", jnp.log(p)), ("l2", p)):
        got = ps.learned_phi_inv(jnp.asarray(ps.psi0(kind)))(p, jnp.log(p))
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-13, atol=1e-13)
    rng = np.random.default_rng(0)
    for _ in range(5):
        psi = jnp.asarray(rng.normal(size=ps.n_params()))
        vals = np.asarray(ps.learned_phi_inv(psi)(p, jnp.log(p)))
        assert np.all(np.isfinite(vals)) and np.all(np.diff(vals) >= -1e-12)  # non-negative kernels


def test_a_constant_learned_phi_inv_is_reported_as_a_step_size_not_a_mirror_map():
    """What a Grid-World search at CPU size found: a = b = 0 and every unit outside [0, 1] (the biases are
    free), so phi^-1 is constant there and D_h = 0; ``rise`` measures it and the table says so."""
    from types import SimpleNamespace

    from mpo.rl import pmd_search

    assert ps.rise(ps.psi0("negentropy", 6)) == pytest.approx(-np.log(1e-3))
    assert ps.rise(ps.psi0("l2", 6)) == pytest.approx(0.999)
    flat = ps.psi0("negentropy", 6)
    flat[1] = -0.3  # b clamped to 0
    flat[2 + 6:2 + 12] = -2.0  # biases: every w p + beta < 0 on [0, 1]
    flat[2 + 12:] = [0.0, 0.4, 0.4, 0.4, 0.4, 0.0]  # (x)+ units switched on, but zero on [0, 1]; x^3, e^x off
    assert ps.rise(flat) == 0.0
    p = SimpleNamespace(estimator="gae", iterations=2, eta=0.1, noise=0.0, objective="final", init="negentropy",
                        map_file=None, rise=None,
                        test=SimpleNamespace(shape=[3, 3]), train=SimpleNamespace(count=2, shape=[3, 3]),
                        strategy=SimpleNamespace(name="open_es", shaping="pair_rank", population=4, sigma=0.05))
    r = SimpleNamespace(name="t", pmd=p)
    runs = [{"map": m, "eta": 0.1, "values": [[0.0, 1.0], [0.0, 2.0]]} for m in ("learned", "negentropy")]
    held = {"column": pmd_search.HELD_OUT, "configurations": 2, "v_star": [3.0, 3.0], "runs": runs}
    gens = [{"mean": 1.0, "wall_s": 1.0}]
    assert "what was learned is a step size, not a mirror map" in pmd_search.table(r, [held], gens, flat)
    assert "step size, not a mirror map" not in pmd_search.table(r, [held], gens, ps.psi0("negentropy", 6))


def test_scaling_to_a_rise_keeps_the_maps_shape_and_a_constant_map_ranks_last(grids, jax_x64):
    """``pmd.rise``: the search learns phi^-1's shape at a fixed scale, so it cannot shrink the proximal
    term away (what the free-scale search found); a constant phi^-1 has no shape and gets NaN."""
    from mpo.es import StrategySpec, member_keys

    rng = np.random.default_rng(2)
    p = jnp.linspace(1e-3, 1.0, 50)
    neg = ps.psi0("negentropy", 6)
    np.testing.assert_allclose(np.asarray(ps.scaled_to_rise(neg, np.log(1e3))), neg, rtol=1e-13)
    for _ in range(3):
        psi = rng.normal(size=ps.n_params(6))
        psi[1] = abs(psi[1])  # some rise
        scaled = np.asarray(ps.scaled_to_rise(jnp.asarray(psi), 2.5))
        assert ps.rise(scaled) == pytest.approx(2.5, rel=1e-12)
        before = np.asarray(ps.learned_phi_inv(jnp.asarray(psi))(p, jnp.log(p)))
        after = np.asarray(ps.learned_phi_inv(jnp.asarray(scaled))(p, jnp.log(p)))
        np.testing.assert_allclose(after - after[0], (before - before[0]) * 2.5 / ps.rise(psi), rtol=1e-10, atol=1e-12)
    flat = neg.copy()
    flat[1] = -0.3  # b clamped to 0, every unit off: constant
    assert np.isnan(np.asarray(ps.scaled_to_rise(flat, 2.5))).all()
    spec = StrategySpec("open_es", 4, shaping="pair_rank")
    out = ps.fitness_fn(grids, SMALL, rise_to=2.5)(np.stack([neg, flat, neg, flat]), member_keys(jax.random.key(0), spec))
    assert np.isfinite(out[[0, 2]]).all() and np.isnan(out[[1, 3]]).all()


@pytest.mark.slow
def test_a_run_records_theorem_2_2s_quantities_and_the_learned_start_equals_the_named_map(grids):
    named = ps.run_batch(grids, lambda _: ps.named_phi_inv("negentropy"), None, SMALL, seed=3)
    learned = ps.run_batch(grids, ps.learned_phi_inv, ps.psi0("negentropy"), SMALL, seed=3)
    assert named.value.shape == (3, 7) and named.q_error.shape == named.policy_step.shape == (3, 6)
    np.testing.assert_allclose(learned.value, named.value, rtol=1e-10, atol=1e-12)
    assert np.all(named.q_error > 0) and np.all((named.policy_step >= 0) & (named.policy_step <= 2))
    assert np.all(np.isfinite(named.value)) and np.mean(named.value[:, -1] - named.value[:, 0]) > 0  # it learns
    other = ps.run_batch(grids, lambda _: ps.named_phi_inv("negentropy"), None, SMALL, seed=4)
    assert not np.array_equal(other.value, named.value)  # the seed draws the samples


def test_antithetic_partners_share_the_configuration_and_the_samples(grids):
    from mpo.es import StrategySpec, member_keys

    spec = StrategySpec("open_es", 4, shaping="pair_rank")
    fit = ps.fitness_fn(grids, SMALL)
    rng = np.random.default_rng(1)
    pop = np.tile(ps.psi0("negentropy") + 0.05 * rng.normal(size=(2, ps.n_params())), (2, 1))
    out = fit(pop, member_keys(jax.random.key(0), spec))
    np.testing.assert_array_equal(out[:2], out[2:])


@pytest.mark.slow
@pytest.mark.parametrize("rise", [None, 2.0])
def test_mpo_rl_pmd_search_with_gae_runs_end_to_end(tmp_path, rise):
    from mpo.cli import main

    out = tmp_path / "run"
    args = ["rl", str(ROOT / "recipes/rl/pmd_search_smoke.yaml"), f"output_dir={out}", "pmd.estimator=gae",
            "pmd.hidden=6", "pmd.sgd={num_envs: 4, num_steps: 8, epochs: 2}"] + ([f"pmd.rise={rise}"] if rise else [])
    assert main(args) == 0
    table = (out / "table.md").read_text()
    assert "SGD (GAE-estimated Q)" in table and ("scaled to rise 2" in table) == bool(rise)
    found = json.loads((out / "search/map.json").read_text())
    assert found["format"] == ps.FORMAT and len(found["psi"]) == ps.n_params(6) and found["estimator"] == "gae"
    if rise:  # the map file is the scaled map: evaluation and map_file need no rise
        assert found["rise"] == rise and ps.rise(np.asarray(found["psi"])) == pytest.approx(rise, rel=1e-9)
    assert (out / "map.png").stat().st_size > 0 and (out / "DONE").is_file()


@pytest.mark.parametrize("override, message", [
    ("pmd.sgd={epoch: 2}", "pmd.sgd.epoch: not an SGD PMD setting"),
    ("pmd.sgd={iterations: 2}", "pmd.sgd.iterations: not an SGD PMD setting"),
    ("pmd.sgd={minibatches: 7}", "minibatches (7) must divide"),
    ("pmd.hidden=7", "a multiple of 6"),
    ("pmd.noise=0.1", "pmd.noise: only read with estimator: exact"),
    ("pmd.sgd={learning_rate: abc}", "learning_rate: expected a number > 0, got 'abc'"),
    ("pmd.sgd={gae_lambda: abc}", "gae_lambda: expected a number in [0, 1]"),
])
def test_bad_gae_settings_are_refused_before_work(override, message, capsys):
    from mpo.cli import main

    assert main(["rl", str(ROOT / "recipes/rl/pmd_search_smoke.yaml"), "pmd.estimator=gae", override, "--dry-run"]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("overrides, message", [
    (["pmd.rise=2"], "pmd.rise: only read with estimator: gae"),
    (["pmd.estimator=gae", "pmd.hidden=6", "pmd.rise=-1"], "pmd.rise: expected a number > 0"),
    (["pmd.estimator=gae", "pmd.hidden=6", "pmd.rise=.inf"], "pmd.rise: expected a finite number"),
])
def test_bad_rise_is_refused_before_work(overrides, message, capsys):
    from mpo.cli import main

    assert main(["rl", str(ROOT / "recipes/rl/pmd_search_smoke.yaml"), *overrides, "--dry-run"]) == 2
    assert message in capsys.readouterr().err
