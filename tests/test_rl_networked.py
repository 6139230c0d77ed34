"""Networked MDPs (mpo.rl.networked): graphs, kernels, Dobrushin coefficients, exact solution, Prop. 4.6."""

import itertools
import math

import numpy as np
import pytest

from mpo.errors import ConfigError
from mpo.rl import dnpg, networked as nw


def test_graphs_and_neighbourhoods():
    g = nw.ring(6)
    assert g.degree.tolist() == [2] * 6
    assert g.distances[0].tolist() == [0, 1, 2, 3, 2, 1]
    members, mask = g.neighbourhood(1)
    assert members[0][mask[0]].tolist() == [0, 1, 5]
    members, mask = g.neighbourhood(3)
    assert mask.all() and sorted(members[2].tolist()) == list(range(6))
    grid = nw.grid(2, 3)  # corners have 2 neighbours, middles 3
    assert grid.degree.tolist() == [2, 3, 2, 2, 3, 2]
    assert grid.distances[0, 5] == 3
    members, mask = grid.neighbourhood(1)
    assert mask.sum(1).tolist() == [3, 4, 3, 3, 4, 3]
    assert members[0][~mask[0]].tolist() == [0]  # padding repeats the agent itself
    apart = nw.from_edges(3, [(0, 1)])
    assert apart.distances[0, 2] == 3  # unreachable: farther than any path
    with pytest.raises(ConfigError, match="agent indices"):
        nw.from_edges(3, [(0, 3)])
    with pytest.raises(ConfigError, match="symmetric"):
        nw.Graph(np.array([[0, 1], [0, 0]], bool))


def _slow_kernel(mdp):
    """P(s' | s, a) by its definition, one entry at a time (an independent reference)."""
    k, ns, na = mdp.n_agents, mdp.n_states, mdp.n_actions
    members, mask = mdp.neighbours
    states = list(itertools.product(range(ns), repeat=k))
    actions = list(itertools.product(range(na), repeat=k))
    out = np.zeros((len(states), len(actions), len(states)))
    for i, s in enumerate(states):
        for j, a in enumerate(actions):
            for t, s2 in enumerate(states):
                p = 1.0
                for agent in range(k):
                    code = 0
                    for pos in range(members.shape[1]):
                        digit = s[members[agent, pos]] if mask[agent, pos] else 0
                        code = code * ns + digit
                    p *= mdp.kernel[agent, s[agent], a[agent], code, s2[agent]]
                out[i, j, t] = p
    return out


def test_global_kernel_is_the_product_of_local_kernels():
    mdp = nw.make_networked_mdp(nw.grid(1, 3), n_states=2, n_actions=2, kappa=0.4, seed=3)
    model = nw.GlobalModel(mdp)
    np.testing.assert_allclose(model.kernel, _slow_kernel(mdp), atol=1e-14)
    np.testing.assert_allclose(model.kernel.sum(-1), 1.0, atol=1e-12)
    # three states per agent, a ring
    mdp3 = nw.make_networked_mdp(nw.ring(3), n_states=3, n_actions=2, kappa=0.3, seed=1)
    np.testing.assert_allclose(nw.GlobalModel(mdp3).kernel, _slow_kernel(mdp3), atol=1e-14)


def test_kappa_zero_kernel_reads_no_neighbour():
    mdp = nw.make_networked_mdp(nw.ring(4), kappa=0.0, seed=2)
    assert np.allclose(mdp.kernel, mdp.kernel[:, :, :, :1, :])
    c = nw.dobrushin_matrix(mdp)
    assert np.allclose(c - np.diag(np.diag(c)), 0.0)


def _brute_force_dobrushin(mdp):
    """C_kj from the global kernel: agent k's next-state law, perturbing agent j's state and action."""
    model = nw.GlobalModel(mdp)
    k, ns = mdp.n_agents, mdp.n_states
    marg = np.stack([np.stack([model.kernel[:, :, model.states[:, i] == x].sum(-1) for x in range(ns)], -1)
                     for i in range(k)])  # (K, S, A, nS)
    c = np.zeros((k, k))
    for j in range(k):
        others_s = np.delete(model.states, j, 1)
        others_a = np.delete(model.actions, j, 1)
        same_s = (others_s[:, None] == others_s[None]).all(-1)
        same_a = (others_a[:, None] == others_a[None]).all(-1)
        for si, ti in zip(*np.nonzero(same_s)):
            for ai, bi in zip(*np.nonzero(same_a)):
                tv = 0.5 * np.abs(marg[:, si, ai] - marg[:, ti, bi]).sum(-1)
                c[:, j] = np.maximum(c[:, j], tv)
    return c


@pytest.mark.parametrize("graph", [nw.ring(4), nw.grid(2, 2), nw.from_edges(4, [(0, 1), (1, 2), (1, 3)])],
                         ids=["ring", "grid", "star"])
def test_dobrushin_matrix_matches_brute_force(graph):
    mdp = nw.make_networked_mdp(graph, kappa=0.35, seed=5, concentration=0.7)
    np.testing.assert_allclose(nw.dobrushin_matrix(mdp), _brute_force_dobrushin(mdp), atol=1e-12)
    c = nw.dobrushin_matrix(mdp)
    beta = 0.3
    assert nw.rho(mdp, beta) == pytest.approx(max(sum(math.exp(beta * mdp.graph.distances[i, j]) * c[i, j]
                                                      for j in range(4)) for i in range(4)))


def test_exact_evaluation_against_iterative_evaluation():
    mdp = nw.make_networked_mdp(nw.ring(3), kappa=0.3, gamma=0.8, seed=4)
    model = nw.GlobalModel(mdp)
    rng = np.random.default_rng(0)
    local = rng.dirichlet(np.ones(2), size=(len(model.states), 3))
    pi = model.joint_policy(local)
    np.testing.assert_allclose(pi.sum(1), 1.0)
    ev = model.evaluate(pi)
    # V by summing gamma^t P_pi^t r_pi; Q from V; d from its series definition
    p_pi = np.einsum("sa,sat->st", pi, model.kernel)
    r_pi = np.einsum("sa,sak->sk", pi, model.reward)
    v, term = np.zeros_like(r_pi), r_pi.copy()
    for _ in range(400):
        v += term
        term = mdp.gamma * p_pi @ term
    np.testing.assert_allclose(ev["v"], v, atol=1e-10)
    np.testing.assert_allclose(ev["q"], model.reward + mdp.gamma * np.einsum("sat,tk->sak", model.kernel, v), atol=1e-10)
    nu = model.mu[:, None] / pi.shape[1] * np.ones_like(pi)
    d, x = np.zeros_like(pi), nu.copy()
    for t in range(400):
        d += (1 - mdp.gamma) * mdp.gamma**t * x
        x = np.einsum("sa,sat->t", x, model.kernel)[:, None] * pi
    np.testing.assert_allclose(ev["d"], d, atol=1e-12)
    assert ev["value"] == pytest.approx(float((model.mu @ v).mean()))


def test_optimal_value_dominates_policies():
    mdp = nw.make_networked_mdp(nw.ring(3), kappa=0.3, seed=6)
    model = nw.GlobalModel(mdp)
    v_star = model.optimal_value()
    rng = np.random.default_rng(1)
    values = [model.evaluate(model.joint_policy(rng.dirichlet(np.ones(2), size=(8, 3))))["value"] for _ in range(20)]
    assert max(values) < v_star
    # a deterministic greedy policy of the optimal Q attains it
    r = model.reward.mean(2)
    v = np.zeros(8)
    for _ in range(2000):
        v = (r + mdp.gamma * model.kernel @ v).max(1)
    greedy = np.eye(len(model.actions))[(r + mdp.gamma * model.kernel @ v).argmax(1)]
    assert model.evaluate(greedy)["value"] == pytest.approx(v_star, abs=1e-9)


def test_exact_model_refuses_large_networks():
    with pytest.raises(ConfigError, match="fewer agents"):
        nw.GlobalModel(nw.make_networked_mdp(nw.ring(10)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_q_and_v_decay_within_proposition_4_6(seed):
    mdp = nw.make_networked_mdp(nw.ring(6), kappa=0.1, gamma=0.9, seed=seed, concentration=5.0)
    model = nw.GlobalModel(mdp)
    pc = dnpg.policy_class(mdp, 0)
    theta = np.random.default_rng(seed).normal(size=(6, pc.dim))  # a local (r = 0) policy: xi = 0
    probs = dnpg.softmax(dnpg.local_logits(pc, theta, dnpg.positions(pc, model.states)))
    m = nw.measured_decay(model, model.evaluate(model.joint_policy(probs)), range(4))
    bounds = [nw.decay_bound(mdp, r)[0] for r in range(4)]
    assert all(math.isfinite(b) for b in bounds)
    assert all(q <= b for q, b in zip(m["q"], bounds))
    assert all(v <= b for v, b in zip(m["v"], bounds))  # xi = 0: the V bound is the Q bound
    assert m["q"][0] > 10 * m["q"][1] > 100 * m["q"][2] > 0  # it does decay, fast
    assert m["q"][3] == 0.0  # N^3_k is the whole ring of 6


def test_decay_bound_is_infinite_when_assumption_4_1_fails():
    mdp = nw.make_networked_mdp(nw.ring(4), kappa=0.6, gamma=0.95, seed=0, concentration=0.3)
    assert mdp.gamma * nw.rho(mdp, 0.0) >= 1
    assert nw.decay_bound(mdp, 2) == (math.inf, math.nan) or math.isinf(nw.decay_bound(mdp, 2)[0])


def test_bad_networks_are_refused():
    with pytest.raises(ConfigError, match="kappa"):
        nw.make_networked_mdp(nw.ring(3), kappa=1.5)
    with pytest.raises(ConfigError, match="gamma"):
        nw.make_networked_mdp(nw.ring(3), gamma=1.0)
    with pytest.raises(ConfigError, match="n_states"):
        nw.make_networked_mdp(nw.ring(3), n_states=1)
