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

    from bench_mujoco import policy as pol, brax_params as bp, numpy_policies as npol

    nets, params = _brax_networks()
    config = pol.PolicyConfig(obs_size=27, action_size=8)
    p, v = bp.from_brax(params, config)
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
    np.testing.assert_allclose(npol.NumpyPolicy(p, config, deterministic=True)(obs)[0], np.asarray(a_brax), atol=1e-5)
    # the JAX form used by the mjx engine is the same function
    from bench_mujoco.evaluate import jax_policy

    a_jax = jax_policy(p, config, deterministic=True)(jnp.asarray(obs), jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(a_jax), np.asarray(a_brax), atol=1e-5)


def test_stochastic_actions_follow_tanh_normal():
    from bench_mujoco import policy as pol, numpy_policies as npol

    config = pol.PolicyConfig(obs_size=5, action_size=2)
    params = pol.init_params(config, seed=3)
    obs = np.zeros((20000, 5))
    a, raw = npol.NumpyPolicy(params, config)(obs, np.random.default_rng(0))
    loc, scale = pol.loc_scale(np, params, obs[:1], config)
    np.testing.assert_allclose(raw.mean(0), loc[0], atol=0.05)
    np.testing.assert_allclose(raw.std(0), scale[0], rtol=0.05)
    np.testing.assert_allclose(a, np.tanh(raw))


def _log_prob_by_autodiff(jnp, params, obs, raw, config):
    """log_prob written out with plain jnp operations, for autodiff to differentiate."""
    x = (obs - params["normalizer/mean"]) / params["normalizer/std"]
    n = len(config.hidden)
    for i in range(n + 1):
        x = x @ params[f"policy/hidden_{i}/kernel"] + params[f"policy/hidden_{i}/bias"]
        if i < n:
            x = 0.5 * x * (1.0 + jnp.tanh(0.5 * x))
    loc, s = x[..., : config.action_size], x[..., config.action_size:]
    scale = jnp.logaddexp(s, 0.0) + config.min_std
    z = (raw - loc) / scale
    log_det = 2.0 * (np.log(2.0) - raw - jnp.logaddexp(-2.0 * raw, 0.0))
    return jnp.sum(-0.5 * z * z - jnp.log(scale) - 0.5 * np.log(2.0 * np.pi) - log_det, axis=-1)


def test_jax_log_prob_derivatives_match_autodiff_in_float64():
    """The dense layers', the swish's and the Gaussian head's hand-written derivatives
    (policy_jax.jax_rules) against autodiff of the same formula, in float64, for parameters,
    observations and stored actions, on rows and on a vmapped stack of (trajectory, step) rows."""
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    from bench_mujoco import policy as pol

    config = pol.PolicyConfig(obs_size=6, action_size=3)
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        params = {k: jnp.asarray(v, jnp.float64) * (3.0 if "kernel" in k else 1.0)
                  for k, v in pol.init_params(config, seed=1).items()}
        params["normalizer/std"] = jnp.full(6, 0.7)
        obs = jnp.asarray(rng.normal(size=(50, 6)) * 4.0)
        raw = jnp.asarray(rng.normal(size=(50, 3)) * 2.0)

        def total(f):
            return lambda p, o, r: jnp.sum(f(jnp, p, o, r, config) * jnp.linspace(-1.0, 2.0, 50))

        ours = jax.grad(total(pol.log_prob), argnums=(0, 1, 2))(params, obs, raw)
        ref = jax.grad(total(_log_prob_by_autodiff), argnums=(0, 1, 2))(params, obs, raw)
        np.testing.assert_allclose(pol.log_prob(jnp, params, obs, raw, config),
                                   _log_prob_by_autodiff(jnp, params, obs, raw, config), rtol=1e-14)
        for k in ref[0]:
            if k.startswith("policy/"):
                # sums of terms of both signs: compare at the scale of the largest entry
                np.testing.assert_allclose(ours[0][k], ref[0][k], rtol=1e-10, atol=1e-12 * np.abs(ref[0][k]).max(),
                                           err_msg=k)
        np.testing.assert_allclose(ours[1], ref[1], rtol=1e-10, atol=1e-12 * np.abs(ref[1]).max())
        np.testing.assert_allclose(ours[2], ref[2], rtol=1e-10, atol=1e-12 * np.abs(ref[2]).max())

        # as training calls it: a stack of agents (vmap) over (trajectory, step) rows
        stack = {k: jnp.stack([v, v * 0.9]) for k, v in params.items()}
        obs3, raw3 = obs.reshape(5, 10, 6), raw.reshape(5, 10, 3)

        def per_agent(f):
            return lambda p: jax.grad(lambda q: jnp.sum(f(jnp, q, obs3, raw3, config) * jnp.linspace(-1.0, 2.0, 50).reshape(5, 10)))(p)

        ours = jax.vmap(per_agent(pol.log_prob))(stack)
        ref = jax.vmap(per_agent(_log_prob_by_autodiff))(stack)
        for k in ref:
            if k.startswith("policy/"):
                np.testing.assert_allclose(ours[k], ref[k], rtol=1e-10, atol=1e-12 * np.abs(ref[k]).max(), err_msg=k)


def test_jax_log_prob_value_is_the_numpy_formula_and_gradients_stay_finite():
    """float32 JAX log_prob equals the formula's value (the rules change derivatives only), and its
    gradient is finite where the pre-activations and the scale's logit are extreme."""
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    from bench_mujoco import policy as pol

    config = pol.PolicyConfig(obs_size=4, action_size=2)
    params = {k: jnp.asarray(v) for k, v in pol.init_params(config, seed=2).items()}
    params["policy/hidden_0/kernel"] = params["policy/hidden_0/kernel"] * 200.0  # swish inputs of +-1e3
    params["policy/hidden_4/bias"] = jnp.asarray([0.0, 0.0, -90.0, 60.0], jnp.float32)  # scale min_std / huge
    obs = jnp.asarray(np.random.default_rng(1).normal(size=(64, 4)), jnp.float32)
    raw = jnp.asarray(np.random.default_rng(2).normal(size=(64, 2)) * 3.0, jnp.float32)
    np.testing.assert_allclose(pol.log_prob(jnp, params, obs, raw, config),
                               _log_prob_by_autodiff(jnp, params, obs, raw, config), rtol=1e-6)
    g = jax.grad(lambda p: jnp.sum(pol.log_prob(jnp, p, obs, raw, config)))(params)
    assert all(bool(jnp.all(jnp.isfinite(v))) for v in g.values())


def test_checkpoint_round_trip_and_format_errors(tmp_path):
    from bench_mujoco import policy as pol, checkpoint as ckpt

    config = pol.PolicyConfig(obs_size=11, action_size=3)
    params = pol.init_params(config, seed=1)
    folder = ckpt.save_checkpoint(tmp_path / "ck", params, config, {"task": {"name": "hopper"}, "steps": 7})
    assert sorted(p.name for p in folder.iterdir()) == ["manifest.json", "policy.safetensors"]
    p2, c2, man = ckpt.load_checkpoint(folder)
    assert c2 == config and man["steps"] == 7 and man["format"] == ckpt.FORMAT
    for k in params:
        np.testing.assert_array_equal(p2[k], params[k])
    assert (folder / "policy.safetensors").stat().st_size < 50_000  # small enough to commit
    # the file is safetensors: an 8-byte header length then JSON, never a pickle
    raw = (folder / "policy.safetensors").read_bytes()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8:8 + n])
    assert header["__metadata__"]["format"] == ckpt.FORMAT
    assert b"\x80\x04" not in raw[:2]

    with pytest.raises(FileFormatError, match="no policy.safetensors"):
        ckpt.load_checkpoint(tmp_path / "missing")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "policy.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(FileFormatError, match="not a readable safetensors"):
        ckpt.load_checkpoint(bad)
    wrong = dict(params)
    wrong.pop("policy/hidden_4/bias")
    with pytest.raises(FileFormatError, match="missing"):
        ckpt.save_checkpoint(tmp_path / "w", wrong, config)


def test_evaluate_into_manifest_native(tmp_path):
    pytest.importorskip("mujoco")
    from bench_mujoco import checkpoint as ckpt, experts, policy as pol

    config = pol.PolicyConfig(obs_size=27, action_size=8)
    folder = ckpt.save_checkpoint(tmp_path / "ck", pol.init_params(config), config, {"task": {"name": "tla"}})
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
