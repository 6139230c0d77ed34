"""The bench policy: brax PPO's network in numpy, checkpoint files, manifests and the CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mpo.errors import FileFormatError


def _brax_networks(obs_size=27, action_size=8, seed=0):
    jax = pytest.importorskip("jax")
    from brax.training.acme import running_statistics, specs
    from brax.training.agents.ppo import networks as ppo_networks

    nets = ppo_networks.make_ppo_networks(obs_size, action_size,
                                          preprocess_observations_fn=running_statistics.normalize)
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    norm = running_statistics.init_state(specs.Array((obs_size,), np.dtype("float32")))
    obs_batch = jax.random.normal(k1, (64, obs_size)) * 3.0 + 1.0
    norm = running_statistics.update(norm, obs_batch)
    params = (norm, nets.policy_network.init(k2), nets.value_network.init(k2))
    return nets, params


@pytest.mark.slow
def test_numpy_policy_matches_brax_network():
    import jax
    import jax.numpy as jnp

    from bench_mujoco import policy as pol

    nets, params = _brax_networks()
    config = pol.PolicyConfig(obs_size=27, action_size=8)
    p, v = pol.from_brax(params, config)
    assert v and all(k.startswith("value/") for k in v)
    obs = np.random.default_rng(0).normal(size=(10, 27)).astype(np.float32)
    brax_logits = np.asarray(nets.policy_network.apply(params[0], params[1], jnp.asarray(obs)))
    ours = pol.logits(np, {k: x.astype(np.float64) for k, x in p.items()}, obs.astype(np.float64), config)
    np.testing.assert_allclose(ours, brax_logits, rtol=1e-4, atol=1e-5)
    dist = nets.parametric_action_distribution
    np.testing.assert_allclose(pol.act(np, p, obs, config)[0], np.asarray(dist.mode(jnp.asarray(brax_logits))),
                               atol=1e-5)
    raw = np.random.default_rng(1).normal(size=(10, 8)).astype(np.float32)
    np.testing.assert_allclose(pol.log_prob(np, p, obs, raw, config),
                               np.asarray(dist.log_prob(jnp.asarray(brax_logits), jnp.asarray(raw))), rtol=1e-4,
                               atol=1e-3)
    # brax's own inference function (deterministic) gives the same actions
    from brax.training.agents.ppo import networks as ppo_networks

    make_policy = ppo_networks.make_inference_fn(nets)
    a_brax, _ = make_policy(params, deterministic=True)(jnp.asarray(obs), jax.random.PRNGKey(0))
    np.testing.assert_allclose(pol.NumpyPolicy(p, config, deterministic=True)(obs)[0], np.asarray(a_brax), atol=1e-5)
    # the JAX form used by the mjx engine is the same function
    from bench_mujoco.evaluate import jax_policy

    a_jax = jax_policy(p, config, deterministic=True)(jnp.asarray(obs), jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(a_jax), np.asarray(a_brax), atol=1e-5)


def test_stochastic_actions_follow_tanh_normal():
    from bench_mujoco import policy as pol

    config = pol.PolicyConfig(obs_size=5, action_size=2)
    params = pol.init_params(config, seed=3)
    obs = np.zeros((20000, 5))
    a, raw = pol.NumpyPolicy(params, config)(obs, np.random.default_rng(0))
    loc, scale = pol.loc_scale(np, params, obs[:1], config)
    np.testing.assert_allclose(raw.mean(0), loc[0], atol=0.05)
    np.testing.assert_allclose(raw.std(0), scale[0], rtol=0.05)
    np.testing.assert_allclose(a, np.tanh(raw))


def test_checkpoint_round_trip_and_format_errors(tmp_path):
    from bench_mujoco import policy as pol

    config = pol.PolicyConfig(obs_size=11, action_size=3)
    params = pol.init_params(config, seed=1)
    folder = pol.save_checkpoint(tmp_path / "ck", params, config, {"task": {"name": "hopper"}, "steps": 7})
    assert sorted(p.name for p in folder.iterdir()) == ["manifest.json", "policy.safetensors"]
    p2, c2, man = pol.load_checkpoint(folder)
    assert c2 == config and man["steps"] == 7 and man["format"] == pol.FORMAT
    for k in params:
        np.testing.assert_array_equal(p2[k], params[k])
    assert (folder / "policy.safetensors").stat().st_size < 50_000  # small enough to commit
    # the file is safetensors: an 8-byte header length then JSON, never a pickle
    raw = (folder / "policy.safetensors").read_bytes()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8:8 + n])
    assert header["__metadata__"]["format"] == pol.FORMAT
    assert b"\x80\x04" not in raw[:2]

    with pytest.raises(FileFormatError, match="no policy.safetensors"):
        pol.load_checkpoint(tmp_path / "missing")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "policy.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(FileFormatError, match="not a readable safetensors"):
        pol.load_checkpoint(bad)
    wrong = dict(params)
    wrong.pop("policy/hidden_4/bias")
    with pytest.raises(FileFormatError, match="missing"):
        pol.save_checkpoint(tmp_path / "w", wrong, config)


def test_evaluate_into_manifest_native(tmp_path):
    pytest.importorskip("mujoco")
    from bench_mujoco import experts, policy as pol

    config = pol.PolicyConfig(obs_size=27, action_size=8)
    folder = pol.save_checkpoint(tmp_path / "ck", pol.init_params(config), config, {"task": {"name": "tla"}})
    man = experts.evaluate_into_manifest(folder, episodes=4, engines=("mujoco",))
    ret = json.loads((folder / "manifest.json").read_text())["returns"]
    assert set(ret) == {"tla", "ant"}  # an agent of the TLA family is measured on both tasks
    for t in ret:
        for mode in ("stochastic", "deterministic"):
            r = ret[t]["mujoco"][mode]
            assert r["n"] == 4 and np.isfinite(r["mean"]) and r["se"] >= 0
    assert man["evaluation"]["errors"] == []
    # same policy, same starts: TLA return = Ant return - leg cost, so never higher
    assert ret["tla"]["mujoco"]["deterministic"]["mean"] <= ret["ant"]["mujoco"]["deterministic"]["mean"] + 1e-9


def test_cli_is_light_and_lists_tasks():
    code = ("import sys; from mpo import cli; cli.build_parser(); "
            "print('heavy' if any(m in sys.modules for m in ('jax', 'brax', 'mujoco')) else 'light')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "light", r.stderr
    r = subprocess.run([sys.executable, "-m", "mpo.cli", "bench", "tasks"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "tla:" in r.stdout and '"leg_penalty": 16.0' in r.stdout
    r = subprocess.run([sys.executable, "-m", "mpo.cli", "bench", "experts", "--task", "tla", "--set", "num_env=4",
                        "--steps", "10"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Did you mean 'num_envs'" in r.stderr
