"""Many agents evaluated in one batch: each environment runs its own agent, on both engines."""

import numpy as np

from bench_mujoco.evaluate import evaluate_agents
from bench_mujoco.native import NativeEngine, run_episodes
from bench_mujoco.numpy_policies import NumpyPolicy, StackedPolicy
from bench_mujoco.policy import PolicyConfig, init_params


def _stack(agents):
    return {k: np.stack([a[k] for a in agents]) for k in agents[0]}


def test_stacked_policy_acts_as_each_agent():
    config = PolicyConfig(obs_size=11, action_size=3)
    agents = [init_params(config, seed=s) for s in range(3)]
    agent_of = np.array([0, 1, 2, 1, 0])
    obs = np.random.default_rng(0).standard_normal((5, 11))
    pol = StackedPolicy(_stack(agents), config, agent_of, deterministic=True)
    a, raw = pol(obs, None, np.arange(5))
    for i, k in enumerate(agent_of):
        ai, _ = NumpyPolicy(agents[k], config, deterministic=True)(obs[i:i + 1])
        np.testing.assert_allclose(a[i], ai[0], rtol=1e-12, atol=1e-12)
    # live subsets: rows are routed by their environment index, not their position
    a_sub, _ = pol(obs[[1, 4]], None, np.array([1, 4]))
    np.testing.assert_allclose(a_sub, a[[1, 4]], rtol=1e-12)


def test_stochastic_noise_of_an_env_does_not_depend_on_the_others():
    config = PolicyConfig(obs_size=11, action_size=3)
    pol = StackedPolicy(_stack([init_params(config, seed=1)] * 2), config, np.array([0, 0, 1, 1]))
    obs = np.zeros((4, 11))
    a_all, _ = pol(obs, np.random.default_rng(5), np.arange(4))
    a_some, _ = pol(obs[[2]], np.random.default_rng(5), np.array([2]))
    np.testing.assert_allclose(a_some[0], a_all[2])


def test_evaluate_agents_native_matches_one_agent_at_a_time():
    config = PolicyConfig(obs_size=11, action_size=3)
    agents = [init_params(config, seed=s) for s in (4, 9)]
    res = evaluate_agents(_stack(agents), config, "hopper", episodes=3, seed=2, deterministic=True, episode_length=30)
    assert res["return"].shape == (2, 3) and res["length"].shape == (2, 3)
    with NativeEngine("hopper") as eng:
        start = eng.reset(np.random.default_rng([2, 7]), 3)
        for k, a in enumerate(agents):
            one = run_episodes(eng, NumpyPolicy(a, config, deterministic=True), 3, np.random.default_rng(0), 30,
                               start=(start.qpos, start.qvel))
            np.testing.assert_allclose(res["return"][k], one["return"], rtol=1e-10)
    assert not np.allclose(res["return"][0], res["return"][1])  # different agents, different returns


def test_evaluate_agents_mjx_agrees_with_native_on_hopper():
    """Hopper's solver converges, so the engines agree closely (docs/bench.md): the mjx path routes
    each agent's environments through that agent's network, from the same start states."""
    config = PolicyConfig(obs_size=11, action_size=3)
    agents = _stack([init_params(config, seed=s) for s in (4, 9)])
    nat = evaluate_agents(agents, config, "hopper", episodes=2, seed=3, deterministic=True, episode_length=25)
    mjx = evaluate_agents(agents, config, "hopper", episodes=2, seed=3, deterministic=True, episode_length=25,
                          engine="mjx")
    assert mjx["return"].shape == (2, 2)
    # the same numpy-drawn start states on both engines: episode by episode, within Hopper's parity
    np.testing.assert_allclose(mjx["return"], nat["return"], atol=1e-2 * 25)
    np.testing.assert_array_equal(mjx["length"], nat["length"])
