"""AMPO on gymnax (mpo.rl.ampo) and its front end (mpo rl, method: ampo): eq. (14)'s target against the
examples it reduces to, bad settings refused, a short run that learns CartPole, and the whole command
with its files and resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import benchmark_script
from mpo.cli import main
from mpo.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
jax = pytest.importorskip("jax")
pytest.importorskip("gymnax")


def test_regression_target_is_npg_for_negentropy_and_projected_q_descent_for_l2():
    from mpo.rl.ampo import regression_target
    from mpo.rl.projections import potential, project

    rng = np.random.default_rng(0)
    q, f = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    eta_prev, eta = 0.7, 1.3
    neg = potential("negentropy")
    lam = np.asarray(project(eta_prev * f, neg).lam)
    t = np.asarray(regression_target(q, f, lam[:, None], eta_prev, eta, neg.phi_inv_zero, "eq14"))
    np.testing.assert_allclose(t, q + eta_prev / eta * f, rtol=1e-12)  # Example 3.7: Q-NPG
    # Example 3.6: with l2, Proj(eta f^{t+1}) for f^{t+1} = target is Proj(pi^t + eta Q)
    l2 = potential("l2")
    prev = project(eta_prev * f, l2)
    t = np.asarray(regression_target(q, f, np.asarray(prev.lam)[:, None], eta_prev, eta, l2.phi_inv_zero))
    np.testing.assert_allclose(np.asarray(project(eta * t, l2).pi), np.asarray(project(np.asarray(prev.pi) + eta * q, l2).pi),
                               atol=1e-12)


@pytest.mark.parametrize("name", ["negentropy", "l2", "tsallis"])
def test_grad_h_target_is_algorithm_1_and_gives_eq14s_policies(name):
    """target: grad_h regresses on Q + grad h(pi^t) / eta_t (Algorithm 1, Line 1): log pi^t for the
    negative entropy, so f stays at the scale of log-probabilities; it differs from eq. (14)'s target
    by the state's lambda^t / eta_t only, so an exact regression gives the same next policy."""
    from mpo.rl.ampo import regression_target
    from mpo.rl.projections import potential, project

    rng = np.random.default_rng(1)
    q, f = rng.normal(size=(6, 4)), 3.0 * rng.normal(size=(6, 4)) + 20.0  # f far from normalised
    eta_prev, eta = 0.8, 1.1
    pot = potential(name)
    prev = project(eta_prev * f, pot)
    lam = np.asarray(prev.lam)[:, None]
    grad_h = regression_target(q, f, lam, eta_prev, eta, pot.phi_inv_zero, "grad_h")
    eq14 = regression_target(q, f, lam, eta_prev, eta, pot.phi_inv_zero, "eq14")
    np.testing.assert_allclose(np.asarray(grad_h) - np.asarray(eq14), np.broadcast_to(lam / eta, q.shape), atol=1e-9)
    np.testing.assert_allclose(np.asarray(project(eta * grad_h, pot).pi), np.asarray(project(eta * eq14, pot).pi),
                               atol=1e-6)
    if name == "negentropy":
        np.testing.assert_allclose(grad_h, q + np.asarray(prev.log_pi) / eta, rtol=1e-12)


@pytest.mark.parametrize("changes, message", [
    ({"target": "eq13"}, "target: expected eq14"),
    ({"num_minibatches": 3}, "num_minibatches (3) must divide"),
    ({"total_timesteps": 10}, "below one update"),
    ({"loss": "ppo", "mirror_map": "l2"}, "loss: ppo trains the softmax policy"),
    ({"eta": 0.0}, "eta: expected a number > 0"),
    ({"mirror_map": "l3"}, "unknown omega-potential 'l3'"),
    ({"projection_renormalize": "maybe"}, "projection_renormalize: expected true or false, got 'maybe'"),
    ({"anneal_lr": "no"}, "anneal_lr: expected true or false, got 'no'"),
])
def test_bad_settings_are_refused(changes, message):
    from mpo.rl.ampo import AMPOConfig

    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        AMPOConfig(**changes)


def test_unknown_environment_names_the_nearest():
    from mpo.rl.ampo import make_env

    with pytest.raises(ConfigError, match="CartPole-v1"):
        make_env("CartPole-v2")


@pytest.mark.slow
def test_ampo_learns_cartpole_in_a_few_updates():
    from mpo.rl.ampo import AMPOConfig, final_return, run_seeds

    cfg = AMPOConfig(mirror_map="l2", total_timesteps=40960, num_envs=8, num_steps=128)
    out = run_seeds(cfg, seeds=2, seed=0)
    assert out["episode_return"].shape == (2, cfg.num_updates)
    assert np.all(out["eta"] == 1.0)
    first = np.nanmean(out["episode_return"][:, :3])
    assert first < 40 and final_return(out, 0.2) > 2 * first  # a random CartPole policy lasts about 22 steps
    grown = run_seeds(cfg.replace(total_timesteps=4096, eta_growth=1.5, mirror_map="tsallis"), seeds=1)
    np.testing.assert_allclose(grown["eta"][0], 1.5 ** np.arange(4), rtol=1e-6)  # geometric step sizes


@pytest.mark.slow
def test_actor_stays_at_the_scale_of_log_probabilities_with_algorithm_1s_target():
    """The late decline's cause (docs/rl.md): with eq. (14)'s target the actor's f adds up every
    update's advantages and keeps growing; with Algorithm 1's grad h(pi^t) (the default) it stays at
    the scale of log pi. Measured on CartPole with the negative entropy over 30 short updates."""
    from mpo.rl.ampo import AMPOConfig, run_seeds

    cfg = AMPOConfig(total_timesteps=30 * 4 * 64, num_envs=4, num_steps=64, update_epochs=4)
    assert cfg.target == "grad_h"
    scale = {t: run_seeds(cfg.replace(target=t), seeds=2)["f_taken_abs"] for t in ("grad_h", "eq14")}
    assert scale["grad_h"][:, -5:].mean() < 1.0
    assert scale["eq14"][:, -5:].mean() > 2 * scale["grad_h"][:, -5:].mean()
    assert scale["eq14"][:, -5:].mean() > 2 * scale["eq14"][:, 5:10].mean()  # and still growing


def test_renormalising_an_early_stopped_projection_gives_a_policy_and_changes_the_run():
    """``projection_renormalize`` (the public code's step after its 10 halvings): a bisection stopped
    after 3 halvings leaves sum pi away from 1, renormalised it is 1; a short run with it differs from
    one without, and both stay finite."""
    import jax.numpy as jnp

    from mpo.rl.ampo import AMPOConfig, projected_policy, run_seeds
    from mpo.rl.projections import potential

    x = jnp.asarray(np.random.default_rng(0).normal(size=(64, 3)) * 3, jnp.float32)
    pot = potential("tsallis", q=1.5)
    raw, lam = projected_policy(x, pot, n_iter=3)
    fixed, lam2 = projected_policy(x, pot, n_iter=3, renormalize=True)
    assert np.abs(np.exp(np.asarray(raw)).sum(-1) - 1).max() > 1e-2
    np.testing.assert_allclose(np.exp(np.asarray(fixed)).sum(-1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(lam), np.asarray(lam2))
    cfg = AMPOConfig(mirror_map={"name": "tsallis", "q": 1.5}, total_timesteps=3 * 4 * 16, num_envs=4, num_steps=16,
                     update_epochs=1, num_minibatches=2, projection_iters=3)
    a = run_seeds(cfg, seeds=2)["entropy"]  # the policy's entropy per update: the returns are too coarse to show it
    b = run_seeds(cfg.replace(projection_renormalize=True), seeds=2)["entropy"]
    assert np.isfinite(a).all() and np.isfinite(b).all() and not np.array_equal(a, b)


def test_progress_is_reported_once_per_update_and_changes_nothing():
    """``on_update`` (the progress bar of ``mpo rl``) sees each update once however many seeds are
    vmapped, and the curves are the same with and without it."""
    from mpo.rl.ampo import AMPOConfig, run_seeds

    cfg = AMPOConfig(mirror_map="negentropy", total_timesteps=3 * 4 * 16, num_envs=4, num_steps=16, update_epochs=1,
                     num_minibatches=2)
    seen = []
    with_bar = run_seeds(cfg, seeds=3, on_update=lambda t: seen.append(int(t)))
    assert sorted(seen) == [0, 1, 2]
    plain = run_seeds(cfg, seeds=3)
    for k in plain:
        np.testing.assert_array_equal(with_bar[k], plain[k])


@pytest.mark.slow
def test_minatar_observations_are_flattened_for_the_same_networks():
    from mpo.rl.ampo import AMPOConfig, run_seeds

    cfg = AMPOConfig(env="Breakout-MinAtar", mirror_map="l2", total_timesteps=1024, num_envs=4, num_steps=128,
                     update_epochs=1, num_minibatches=2)
    out = run_seeds(cfg, seeds=1)
    assert out["episode_return"].shape == (1, 2) and np.all(np.isfinite(out["actor_loss"]))


@pytest.mark.slow
def test_mpo_rl_ampo_writes_table_curves_plots_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["rl", str(ROOT / "recipes/rl/ampo_smoke.yaml"), f"output_dir={out}",
            "ampo.rows=[{name: negentropy}, {name: ppo, loss: ppo}]"]
    assert main(args) == 0
    table = (out / "table.md").read_text()
    assert "| negentropy | ampo | negentropy | 1 |" in table and "| ppo | ppo | (softmax) |" in table
    curve = json.loads((out / "curves/CartPole-v1/negentropy.json").read_text())
    assert np.asarray(curve["episode_return"]).shape == (2, 10) and curve["env_steps_per_seed"] == 2560
    ret, k = np.asarray(curve["episode_return"]), curve["final_updates"]
    assert k == 1  # the last 10% of 10 updates
    assert curve["final_return"] == pytest.approx(np.mean(np.nanmean(ret[:, -k:], axis=1)))
    assert (out / "figure1_CartPole-v1.png").stat().st_size > 0 and (out / "DONE").is_file()
    for k in ("f_taken_abs", "entropy", "logged_return", "actor_loss"):  # the decline's diagnostics
        assert np.asarray(curve[k]).shape == (2, 10)
    decline = benchmark_script("ampo_decline")
    read = decline.report([out], threshold=None, drop=100.0)  # the decline's reading of this folder
    assert "| negentropy | 2 | " in read and (out / "decline_CartPole-v1.png").stat().st_size > 0
    assert main(args) == 0  # finished: returns at once
    assert main([*args, "ampo.seeds=3"]) == 2  # another recipe into the same folder is refused
    assert "seeds" in capsys.readouterr().err


@pytest.mark.parametrize("override, message", [
    ("ampo.settings.learnig_rate=1", "ampo.settings.learnig_rate: not an AMPOConfig setting"),
    ("ampo.rows.0.settings.eta=2", "ampo.rows.0.settings.eta: not an AMPOConfig setting"),
    ("network.agents=4", "network: only read with method: dnpg"),
    ("ampo.rows.1.mirror_map=l3", "unknown omega-potential 'l3'"),
    ("ampo.envs=[CartPol-v1]", "not a gymnax environment"),
    ("ampo.rows.1.name=negentropy", "named twice"),
    # a map's parameter as text or a truth value, named by its key (not a traceback from the map's code)
    ("ampo.rows.2.mirror_map={name: tsallis, q: high}",
     "ampo.rows.2.mirror_map: mirror map 'tsallis': parameter 'q' must be a finite number, got 'high'"),
    ("ampo.rows.2.mirror_map={name: tsallis, q: true}", "parameter 'q' must be a finite number, got True"),
    # a setting of the wrong type, named by its key (gamma as text was a TypeError from comparing it)
    ("ampo.settings.gamma=abc", "ampo.settings.gamma: expected a number, got 'abc'"),
    ("ampo.rows.0.settings.projection_renormalize=maybe",
     "ampo.rows.0.settings.projection_renormalize: expected true or false, got 'maybe'"),
])
def test_bad_ampo_recipes_are_refused_before_work(override, message, capsys):
    assert main(["rl", str(ROOT / "recipes/rl/ampo_smoke.yaml"), override, "--dry-run"]) == 2
    assert message in capsys.readouterr().err
