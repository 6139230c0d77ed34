"""Offline preference optimisation of stacked agents (bench_mujoco.offline) on tiny synthetic data.

Rows 4, trajectories of at most 7 steps, the bench's network (obs 27, action 8). Each train_agents stage
compiles one program; a persistent compilation cache in a temporary folder lets the runs of this file
that compile the same program (the lone agents of the vmap test) reuse it.
"""

import math

import numpy as np
import pytest

import mpo

N, T, OBS, ACT = 4, 7, 27, 8


pytestmark = pytest.mark.usefixtures("jax_compilation_cache")  # tests/conftest.py


def _config():
    from bench_mujoco.policy import PolicyConfig

    return PolicyConfig(obs_size=OBS, action_size=ACT)


def _data(seed=0):
    rng = np.random.default_rng(seed)
    d = {}
    for side in ("c", "r"):
        lengths = rng.integers(3, T + 1, N).astype(np.int32)
        obs = rng.normal(size=(N, T, OBS)).astype(np.float32)
        raw = rng.normal(size=(N, T, ACT)).astype(np.float32)
        dead = np.arange(T)[None, :] >= lengths[:, None]
        obs[dead], raw[dead] = 0.0, 0.0
        d.update({f"obs_{side}": obs, f"raw_{side}": raw, f"len_{side}": lengths})
    d["len_c"][0], d["len_r"][1] = T, 3  # both extremes occur
    return d


def _stack(params_list):
    return {k: np.stack([p[k] for p in params_list]) for k in params_list[0]}


def _stage(name, epochs, **hp):
    from bench_mujoco.offline import Stage

    return Stage(mpo.objective(name, **hp), epochs, name)


# -- log-likelihoods ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rows", [False, True])
def test_trajectory_logp_sums_the_valid_steps_only(rows):
    import jax.numpy as jnp

    from bench_mujoco import offline
    from bench_mujoco.policy import init_params, log_prob

    config = _config()
    params = init_params(config, seed=5)
    params["normalizer/mean"] = np.linspace(-1, 1, OBS).astype(np.float32)
    params["normalizer/std"] = np.linspace(0.5, 2, OBS).astype(np.float32)
    d = _data(1)
    obs, raw, lengths = d["obs_c"].copy(), d["raw_c"].copy(), d["len_c"]
    # what lies after the end must not count, whatever it is
    dead = np.arange(T)[None, :] >= lengths[:, None]
    obs[dead], raw[dead] = 7.0, -3.0
    got = np.asarray(offline.trajectory_logp({k: jnp.asarray(v) for k, v in params.items()}, jnp.asarray(obs),
                                             jnp.asarray(raw), jnp.asarray(lengths), config, rows=rows))
    p64 = {k: v.astype(np.float64) for k, v in params.items()}
    per_step = log_prob(np, p64, obs.astype(np.float64), raw.astype(np.float64), config)  # (N, T)
    want = np.array([per_step[i, : lengths[i]].sum() for i in range(N)])
    assert got.shape == (N,)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-3)


def test_trajectory_logp_on_rows_has_the_gradient_of_the_trajectory_layout():
    """The stacked pass's rows layout changes only the order of XLA's sums, not the gradient."""
    import jax
    import jax.numpy as jnp

    from bench_mujoco import offline
    from bench_mujoco.policy import init_params

    config = _config()
    params = {k: jnp.asarray(v) for k, v in init_params(config, seed=6).items()}
    d = _data(7)
    obs, raw, lengths = (jnp.asarray(np.stack([d[f"{k}_c"], d[f"{k}_r"]])) for k in ("obs", "raw", "len"))

    def grad(rows):
        def f(p):
            lp = offline.trajectory_logp(p, obs, raw, lengths, config, rows=rows)
            return jnp.sum(lp * jnp.linspace(-1.0, 2.0, lp.size).reshape(lp.shape))
        return jax.grad(f)(params)

    g0, g1 = grad(False), grad(True)
    assert set(g0) == set(g1)
    for k in g0:
        np.testing.assert_allclose(np.asarray(g1[k]), np.asarray(g0[k]), rtol=2e-5, atol=1e-5 * float(jnp.abs(g0[k]).max()))


def test_dataset_normalizer_ignores_steps_after_the_end():
    from bench_mujoco.offline import dataset_normalizer

    rng = np.random.default_rng(0)
    obs = rng.normal(2.0, 3.0, (5, 2, T, OBS)).astype(np.float32)
    lengths = rng.integers(1, T + 1, (5, 2))
    dead = np.arange(T)[None, None, :] >= lengths[..., None]
    obs[dead] = 1e6  # garbage after the end
    obs[..., 3] = np.where(dead, obs[..., 3], 4.0)  # a constant feature: std floored at 1e-3
    norm = dataset_normalizer(obs, lengths)
    valid = obs[~dead].astype(np.float64)  # (steps, OBS)
    assert valid.shape[0] == lengths.sum()
    np.testing.assert_allclose(norm["normalizer/mean"], valid.mean(0), rtol=1e-5, atol=1e-5)
    want_std = np.maximum(valid.std(0), 1e-3)
    np.testing.assert_allclose(norm["normalizer/std"], want_std, rtol=1e-4)
    assert norm["normalizer/std"][3] == pytest.approx(1e-3)
    assert norm["normalizer/mean"].dtype == np.float32 and norm["normalizer/std"].shape == (OBS,)


def test_initial_params_stack_copies_or_distinct_random_agents():
    from bench_mujoco import offline
    from bench_mujoco.policy import check_params, init_params

    config = _config()
    norm = {"normalizer/mean": np.full(OBS, 0.5, np.float32), "normalizer/std": np.full(OBS, 2.0, np.float32)}
    rnd = offline.initial_params(config, 3, "random", seed=1, normalizer=norm)
    assert rnd["policy/hidden_0/kernel"].shape == (3, OBS, 32)
    assert not np.array_equal(rnd["policy/hidden_0/kernel"][0], rnd["policy/hidden_0/kernel"][1])
    np.testing.assert_array_equal(rnd["normalizer/std"], 2.0)
    check_params({k: v[2] for k, v in rnd.items()}, config)
    base = init_params(config, seed=9)
    copies = offline.initial_params(config, 2, base, seed=0)
    for k in base:
        np.testing.assert_array_equal(copies[k][1], base[k])
    with pytest.raises(ValueError, match="random"):
        offline.initial_params(config, 2, "randm", seed=0)


# -- training ---------------------------------------------------------------------------------------------------


def test_vmapped_agents_train_as_if_each_trained_alone():
    """Three agents in one program end where three lone runs end: the agents do not interact.

    One minibatch holds all rows (minibatch_size == rows), so the per-agent shuffling key only orders
    the rows inside it and the mean loss does not depend on it."""
    from bench_mujoco import offline

    config = _config()
    data = _data(2)
    init = offline.initial_params(config, 3, "random", seed=4)
    stages = [_stage("ipo", 1, tau=0.5), _stage("ta_mpo", 2, beta=0.5)]
    settings = offline.OptimizerSettings(minibatch_size=N, learning_rate=1e-2)
    together, metrics = offline.train_agents(data, stages, config, init, settings, seed=0)
    assert metrics["agents"] == 3 and [s["stage"] for s in metrics["stages"]] == ["ipo", "ta_mpo"]
    assert [len(s["per_epoch"]) for s in metrics["stages"]] == [1, 2]
    assert all(len(e["loss"]) == 3 for s in metrics["stages"] for e in s["per_epoch"])
    for a in range(3):
        alone, _ = offline.train_agents(data, stages, config, {k: v[a:a + 1] for k, v in init.items()}, settings,
                                        seed=100 + a)
        for k in together:
            np.testing.assert_allclose(together[k][a], alone[k][0], rtol=1e-5, atol=1e-5, err_msg=f"agent {a} {k}")
    # the agents moved, and differently (different starting points)
    moved = np.abs(together["policy/hidden_4/kernel"] - init["policy/hidden_4/kernel"]).max(axis=(1, 2))
    assert (moved > 1e-3).all()
    # the normaliser is not trained
    np.testing.assert_array_equal(together["normalizer/mean"], init["normalizer/mean"])


def test_one_program_for_the_pair_objectives_trains_each_as_its_own_program_would(monkeypatch):
    """Stage.program_objectives: one compiled program holds the run's pair objectives (a lax.switch
    picks the stage's own), and each trains exactly as in a program of its own, whatever else the
    program holds: a reference-free objective beside reference objectives, TA-MPO's progress, a
    two-step plan whose SFT stage keeps its own program, a stage with its own learning rate (traced,
    not compiled in). Two programs are compiled, not five."""
    from bench_mujoco import offline
    from bench_mujoco.offline import Stage

    config = _config()
    data = _data(3)
    init = offline.initial_params(config, 2, "random", seed=5)
    settings = offline.OptimizerSettings(minibatch_size=2, learning_rate=1e-2)
    sft = mpo.objective("sft")
    objectives = [mpo.objective("cpo"), mpo.objective("dpo", beta=0.5), mpo.objective("ta_mpo", beta=0.5)]
    program = offline.one_program([sft, *objectives, mpo.objective("cpo")])
    assert [o.name for o in program] == ["cpo", "dpo", "ta_mpo"]  # SFT apart, the repeated CPO once

    def plan(obj, shared):
        first = [Stage(sft, 1, "sft", program_objectives=program if shared else ())] if obj.name == "dpo" else []
        lr = 3e-3 if obj.name == "dpo" else None
        return first + [Stage(obj, 2, obj.name, lr, program_objectives=program if shared else ())]

    own = {o.name: offline.train_agents(data, plan(o, False), config, init, settings, seed=1) for o in objectives}
    compiled = []
    real = offline.make_epoch_program
    monkeypatch.setattr(offline, "make_epoch_program", lambda spec: compiled.append(spec.objective.name) or real(spec))
    offline.epoch_program.cache_clear()
    for o in objectives:
        params, metrics = offline.train_agents(data, plan(o, True), config, init, settings, seed=1)
        for k in params:
            np.testing.assert_allclose(params[k], own[o.name][0][k], rtol=1e-6, atol=1e-7, err_msg=f"{o.name} {k}")
        np.testing.assert_allclose(metrics["stages"][-1]["per_epoch"][-1]["loss"],
                                   own[o.name][1]["stages"][-1]["per_epoch"][-1]["loss"], rtol=1e-6)
    assert compiled == ["cpo", "sft"]  # the pair program (built for the first stage that needs it) and SFT's
    with pytest.raises(ValueError, match="not among its program_objectives"):
        offline.train_agents(data, [Stage(mpo.objective("ipo"), 1, "ipo", program_objectives=program)], config, init,
                             settings)


def _separable_data(config, params, seed=0):
    """Pairs whose chosen raw actions are the policy's means (on the chosen observations) and whose
    rejected ones lie far from them."""
    from bench_mujoco.policy import loc_scale

    d = _data(seed)
    p64 = {k: v.astype(np.float64) for k, v in params.items()}
    loc_c, _ = loc_scale(np, p64, d["obs_c"].astype(np.float64), config)
    loc_r, scale_r = loc_scale(np, p64, d["obs_r"].astype(np.float64), config)
    d["raw_c"] = loc_c.astype(np.float32)
    sign = np.sign(np.random.default_rng(seed).normal(size=loc_r.shape))
    d["raw_r"] = (loc_r + 3.0 * scale_r * sign).astype(np.float32)
    return d


def _one_stage_loss_curve(name, **hp):
    from bench_mujoco import offline

    config = _config()
    init = offline.initial_params(config, 2, "random", seed=0)
    data = _separable_data(config, {k: v[0] for k, v in init.items()})
    _, metrics = offline.train_agents(data, [_stage(name, 6, **hp)], config, init,
                                      offline.OptimizerSettings(minibatch_size=2, learning_rate=3e-3), seed=0)
    losses = np.array([e["loss"] for e in metrics["stages"][0]["per_epoch"]])  # (epochs, agents)
    return losses, metrics


def test_one_stage_dpo_lowers_its_loss():
    """Starting at its reference every margin is 0: the gradient there must not vanish (a JAX softplus
    written as max(x, 0) + log1p(e^-|x|) had a zero gradient at 0, so DPO stages never moved)."""
    losses, _ = _one_stage_loss_curve("dpo", beta=0.5)
    assert (losses[0] <= math.log(2.0) + 1e-6).all()  # the first step's margin is 0: loss log 2
    assert (losses[0] > losses[-1]).all(), losses


def test_one_stage_ipo_lowers_its_loss():
    """The same machinery with a reference objective that has no softplus: the loss decreases."""
    losses, metrics = _one_stage_loss_curve("ipo", tau=0.5)
    assert (losses[0] > losses[-1]).all(), losses
    acc = metrics["stages"][0]["per_epoch"][-1]["accuracy"]
    assert min(acc) == 1.0  # chosen (at the mean) is more likely than rejected (3 std away) in every pair


def test_the_reference_of_a_later_stage_is_the_policy_after_the_stage_before():
    """sft for 2 epochs, then dpo: the DPO reference is the SFT policy, so DPO's first loss is log 2.

    minibatch_size == rows: one step per epoch, so the epoch mean is the first step's loss."""
    from bench_mujoco import offline

    config = _config()
    init = offline.initial_params(config, 2, "random", seed=1)
    data = _data(3)
    settings = offline.OptimizerSettings(minibatch_size=N, learning_rate=1e-2)
    _, metrics = offline.train_agents(data, [_stage("sft", 2), _stage("dpo", 1, beta=1.0)], config, init, settings,
                                      seed=0)
    sft, dpo = metrics["stages"]
    assert sft["steps_per_epoch"] == 1 and dpo["objective"]["name"] == "dpo"
    assert sft["per_epoch"][0]["loss"] != sft["per_epoch"][1]["loss"]  # SFT moved the policy
    np.testing.assert_allclose(dpo["per_epoch"][0]["loss"], math.log(2.0), rtol=1e-6)
    # had the reference been the starting policy, the first DPO loss would not be log 2
    sft_only, _ = offline.train_agents(data, [_stage("sft", 2)], config, init, settings, seed=0)

    def lp(p, s):
        return np.asarray(offline.trajectory_logp(p, data[f"obs_{s}"], data[f"raw_{s}"], data[f"len_{s}"], config))

    p0 = {k: v[0] for k, v in init.items()}
    p1 = {k: v[0] for k, v in sft_only.items()}
    margin = (lp(p1, "c") - lp(p0, "c")) - (lp(p1, "r") - lp(p0, "r"))
    wrong = np.mean(np.logaddexp(0.0, -margin))
    assert abs(wrong - math.log(2.0)) > 1e-3


def test_a_one_stage_reference_objective_uses_the_starting_policy():
    """A first-stage IPO: the reference is the starting policy, so the first margin is 0 and the first
    loss is (0 - 1/(2 tau))^2 exactly."""
    from bench_mujoco import offline

    config = _config()
    init = offline.initial_params(config, 2, "random", seed=2)
    _, metrics = offline.train_agents(_data(4), [_stage("ipo", 1, tau=0.25)], config, init,
                                      offline.OptimizerSettings(minibatch_size=N), seed=0)
    np.testing.assert_allclose(metrics["stages"][0]["per_epoch"][0]["loss"], (1 / (2 * 0.25)) ** 2, rtol=1e-6)


def test_fewer_rows_than_a_minibatch_is_an_error():
    from bench_mujoco import offline
    from mpo.errors import MPOError

    config = _config()
    with pytest.raises(MPOError, match="fewer than one minibatch"):
        offline.train_agents(_data(), [_stage("sft", 1)], config, offline.initial_params(config, 1, "random", 0),
                             offline.OptimizerSettings(minibatch_size=N + 1), where="cell x")


def test_an_infinite_log_likelihood_stops_training_naming_stage_and_agent():
    from bench_mujoco import offline

    config = _config()
    data = _data(5)
    data["raw_c"][2, 1, 0] = 1e30  # z^2 overflows float32: -inf log-likelihood, inf SFT loss
    init = offline.initial_params(config, 2, "random", seed=0)
    with pytest.raises(offline.NonFiniteLoss) as e:
        offline.train_agents(data, [_stage("sft", 2)], config, init,
                             offline.OptimizerSettings(minibatch_size=N, learning_rate=1e-2), where="cell base / SFT")
    msg = str(e.value)
    assert "cell base / SFT" in msg and "stage 0 (sft)" in msg and "epoch 0" in msg and "agent 0" in msg


def test_a_nan_loss_of_one_agent_names_that_agent():
    """Huge observations blow up only the agent whose normaliser does not tame them."""
    from bench_mujoco import offline

    config = _config()
    data = _data(6)
    data["obs_r"][:, :2] = 1e30
    init = offline.initial_params(config, 3, "random", seed=0)
    init["normalizer/std"][[0, 2]] = 1e35  # agents 0 and 2 see 1e30 as about 0; agent 1 does not
    with pytest.raises(offline.NonFiniteLoss) as e:
        offline.train_agents(data, [_stage("ipo", 1)], config, init, offline.OptimizerSettings(minibatch_size=N),
                             where="cell c")
    msg = str(e.value)
    # IPO's rejected log-ratio is -inf - (-inf) = NaN for agent 1 only
    assert "stage 0 (ipo)" in msg and "agent 1," in msg and "cell c" in msg and "not finite" in msg


def test_a_stage_learning_rate_replaces_the_default():
    from bench_mujoco import offline
    from bench_mujoco.offline import Stage, OptimizerSettings
    from bench_mujoco.policy import init_params

    config = _config()
    start = _stack([init_params(config, seed=2)])
    still, m = offline.train_agents(_data(2), [Stage(mpo.objective("sft"), 1, "sft", learning_rate=1e-9)], config,
                                    start, OptimizerSettings(learning_rate=1e-2), seed=0)
    moved, _ = offline.train_agents(_data(2), [Stage(mpo.objective("sft"), 1, "sft")], config, start,
                                    OptimizerSettings(learning_rate=1e-2), seed=0)
    k = "policy/hidden_0/kernel"
    assert np.abs(still[k] - start[k]).max() < 1e-6 < np.abs(moved[k] - start[k]).max()
    assert m["stages"][0]["learning_rate"] == 1e-9
