"""Grid-World as an exact tabular MDP (mpo.rl.gridworld) and tabular PMD in JAX (mpo.rl.pmd_jax).

The dynamics are checked on toy grids against probabilities worked out by hand; the JAX PMD against
the NumPy ``tabular.policy_mirror_descent``, Proposition 4.2 (exact Q: values never decrease) and
Theorem 2.2 (3) (noisy Q: the decrease is bounded), and vmap against one run per configuration.
"""

from __future__ import annotations

import numpy as np
import pytest

from mpo.errors import ConfigError
from mpo.rl import gridworld as G
from mpo.rl import tabular as T

UP, RIGHT, DOWN, LEFT, STAY = range(5)
SMALL = dict(shape=(3, 4), n_objects=2, n_walls=2)  # 48 states
N_ITER = 25  # one scan length for every JAX test, so compilations are shared


def line_grid(pt=0.3, pr=0.2):
    """1 x 3 grid, agent starts at (0, 0), one object (+1) at (0, 2)."""
    return G.GridConfig((1, 3), (G.GridObject((0, 2), 1.0, pt, pr),), start=(0, 0), gamma=0.9)


def square_grid():
    """2 x 2 grid, wall at (0, 1), start (0, 0); object 0 (-0.5, p_term 0.4, p_resp 0.25) at (1, 1),
    object 1 (0.8, 0, 0.6) at (1, 0)."""
    walls = [[False, True], [False, False]]
    objs = (G.GridObject((1, 1), -0.5, 0.4, 0.25), G.GridObject((1, 0), 0.8, 0.0, 0.6))
    return G.GridConfig((2, 2), objs, walls, (0, 0), gamma=0.9)


def support(P, s, a):
    row = P[s, a]
    return {int(t): row[t] for t in np.flatnonzero(row)}


def assert_row(P, s, a, expected):
    got = support(P, s, a)
    assert set(got) == set(expected), (got, expected)
    for t, p in expected.items():
        assert got[t] == pytest.approx(p, abs=1e-15)


# --------------------------------------------------------------------------------------------------
# Dynamics
# --------------------------------------------------------------------------------------------------

def test_line_grid_collection_termination_and_respawn_by_hand():
    pt, pr = 0.3, 0.2
    cfg = line_grid(pt, pr)
    P, r, mu = G.transition_arrays(cfg)
    s = lambda cell, exists: cfg.state_index((0, cell), [exists])  # noqa: E731
    assert cfg.n_states == 6 and P.shape == (6, 5, 6)
    assert_row(mu[None, None], 0, 0, {s(0, True): 1.0})
    # collecting: reward 1, the object is gone; with p_terminate a reset to the start state
    assert r[s(1, True), RIGHT] == 1.0
    assert_row(P, s(1, True), RIGHT, {s(2, False): 1 - pt, s(0, True): pt})
    # an absent object respawns with p_respawn (standing on its cell does not collect it yet) ...
    assert r[s(2, False), STAY] == 0.0
    assert_row(P, s(2, False), STAY, {s(2, True): pr, s(2, False): 1 - pr})
    # ... and 'stay' collects it once it is back
    assert r[s(2, True), STAY] == 1.0
    assert_row(P, s(2, True), STAY, {s(2, False): 1 - pt, s(0, True): pt})
    # edges block; respawn happens wherever the agent is
    assert_row(P, s(0, True), LEFT, {s(0, True): 1.0})
    assert_row(P, s(0, True), UP, {s(0, True): 1.0})
    assert_row(P, s(0, False), RIGHT, {s(1, False): 1 - pr, s(1, True): pr})
    assert r[s(0, True)].tolist() == [0.0] * 5


def test_square_grid_walls_and_independent_respawns_by_hand():
    cfg = square_grid()
    P, r, _ = G.transition_arrays(cfg)
    s = lambda cell, e0, e1: cfg.state_index(cell, [e0, e1])  # noqa: E731
    assert cfg.n_states == 4 * 4
    # the wall at (0, 1) blocks 'right' from (0, 0) and 'up' from (1, 1)
    assert_row(P, s((0, 0), True, True), RIGHT, {s((0, 0), True, True): 1.0})
    assert_row(P, s((1, 1), False, True), UP, {s((1, 1), False, True): 0.75, s((1, 1), True, True): 0.25})
    # two absent objects respawn independently
    q0, q1 = 0.25, 0.6
    assert_row(P, s((0, 0), False, False), DOWN, {
        s((1, 0), False, False): (1 - q0) * (1 - q1), s((1, 0), True, False): q0 * (1 - q1),
        s((1, 0), False, True): (1 - q0) * q1, s((1, 0), True, True): q0 * q1})
    # collecting object 1 (p_terminate 0): it cannot respawn in the same step, object 0 can
    assert r[s((0, 0), False, True), DOWN] == pytest.approx(0.8)
    assert_row(P, s((0, 0), False, True), DOWN, {s((1, 0), False, False): 1 - q0, s((1, 0), True, False): q0})
    # collecting object 0 (p_terminate 0.4): object 1 stays; a reset w.p. 0.4
    assert r[s((1, 0), True, True), RIGHT] == pytest.approx(-0.5)
    assert_row(P, s((1, 0), True, True), RIGHT, {s((1, 1), False, True): 0.6, s((0, 0), True, True): 0.4})


def test_rows_are_distributions_and_state_counts():
    counts = {"dense": 1936, "sparse": 676, "long": 1936, "longer": 2592, "long_dense": 1936}
    for name, n in counts.items():
        cfg = G.oh_config(name)
        assert cfg.n_states == n == cfg.n_cells * 2**cfg.n_objects
    for cfg in (G.oh_dense(), G.random_config(3), square_grid()):
        P, r, mu = G.transition_arrays(cfg)
        assert P.shape == (cfg.n_states, 5, cfg.n_states) and r.shape == (cfg.n_states, 5)
        assert np.all(P >= 0)
        np.testing.assert_allclose(P.sum(-1), 1.0, atol=1e-14)
        assert mu.sum() == pytest.approx(1.0) and np.all(np.abs(r) <= 1.0)
    with pytest.raises(ConfigError, match="states"):
        G.transition_arrays(G.oh_dense(), max_states=1000)


@pytest.mark.parametrize("name", ["longer", "long_dense"])
def test_walls_are_never_entered(name):
    cfg = G.oh_config(name)
    walls = cfg.wall_mask.ravel()
    nxt = G.move_table(cfg)
    assert not walls[nxt[~walls]].any()
    P, _, mu = G.transition_arrays(cfg)
    wall_states = walls[np.arange(cfg.n_states) % cfg.n_cells]
    assert mu[wall_states].sum() == 0.0
    assert P[~wall_states][:, :, wall_states].max() == 0.0
    # a cell next to the wall: moving into it stays put
    if name == "longer":
        c = cfg.cell_index(4, 3)
        assert nxt[c, RIGHT] == c and nxt[c, LEFT] == cfg.cell_index(4, 2)
        assert nxt[cfg.cell_index(1, 3), RIGHT] == cfg.cell_index(1, 4)  # the door


def test_oh_configuration_values_follow_groove():
    d = G.oh_dense()
    assert [(o.reward, o.p_terminate, o.p_respawn) for o in d.objects] == [
        (1.0, 0.0, 0.05), (1.0, 0.0, 0.05), (-1.0, 0.5, 0.1), (-1.0, 0.0, 0.5)]
    assert [d.cell_index(*o.cell) for o in d.objects] == [1 * 11 + 3, 3 * 11 + 7, 8 * 11 + 7, 9 * 11 + 2]
    assert G.oh_longer().wall_mask.sum() == 9 - 2 and G.oh_long_dense().wall_mask.sum() == 11 + 11 - 1 - 4
    assert all(c.gamma == 0.99 for c in (f() for f in G.OH_CONFIGS.values()))


def test_random_config_distribution():
    cfgs = [G.random_config(s, shape=(5, 6), n_objects=3, n_walls=8) for s in range(40)]
    assert G.random_config(7) == G.random_config(7) and G.random_config(7) != G.random_config(8)
    assert {c.n_states for c in cfgs} == {30 * 8}
    rew = np.array([[o.reward for o in c.objects] for c in cfgs])
    pt = np.array([[o.p_terminate for o in c.objects] for c in cfgs])
    pr = np.array([[o.p_respawn for o in c.objects] for c in cfgs])
    assert np.all(rew[:, 0] >= 0) and rew.min() < 0 and np.all(np.abs(rew) <= 1)
    assert np.all((pt >= 1e-2) & (pt <= 1)) and np.all((pr >= 1e-3) & (pr <= 1e-1))
    for c in cfgs:
        assert c.wall_mask.sum() == 8 and G._connected(~c.wall_mask, tuple(np.argwhere(c.start_probs)[0]))


def test_unit_rewards_shift_values_by_a_constant():
    cfg = G.random_config(5, shape=(3, 3), n_objects=2, n_walls=1)
    raw, unit = G.tabular_model(cfg), G.tabular_model(cfg, reward_scale="unit")
    assert unit.r.min() >= 0 and unit.r.max() <= 1
    pi = np.random.default_rng(0).dirichlet(np.ones(5), size=raw.n_states)
    np.testing.assert_allclose(T.policy_evaluation(unit, pi)[0],
                               G.unit_value(T.policy_evaluation(raw, pi)[0], cfg.gamma), atol=1e-10)
    # PMD with eta on r' = (r + 1)/2 is PMD with eta/2 on r
    a = T.policy_mirror_descent(unit, "l2", np.full(5, 0.4)).policies
    b = T.policy_mirror_descent(raw, "l2", np.full(5, 0.2)).policies
    np.testing.assert_allclose(a, b, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# PMD in JAX
# --------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def J():
    pytest.importorskip("jax")
    from mpo.rl import pmd_jax

    return pmd_jax


@pytest.fixture(scope="module")
def small():
    return G.tabular_model(G.random_config(11, **SMALL))


@pytest.mark.parametrize("pot", ["negentropy", "l2"])
def test_jax_pmd_equals_numpy(J, small, pot):
    etas = T.step_sizes("geometric", 0.3, N_ITER, nu=3.0)
    ref = T.policy_mirror_descent(small, pot, etas)
    run = J.run_pmd(small, pot, etas, keep_policies=True)
    np.testing.assert_allclose(run.policies, ref.policies, atol=1e-9)
    np.testing.assert_allclose(run.value, ref.values @ small.mu, atol=1e-9)
    np.testing.assert_array_equal(run.policy, run.policies[-1])
    steps = np.abs(np.diff(ref.policies, axis=0)).sum(-1).max(-1)
    np.testing.assert_allclose(run.policy_step, steps, atol=1e-9)
    assert np.all(run.q_error == 0.0)


@pytest.mark.parametrize("pot", ["negentropy", "l2", {"name": "tsallis", "q": 1.5}])
def test_exact_q_values_never_decrease(J, small, pot):
    run = J.run_pmd(small, pot, np.full(N_ITER, 0.5))
    assert np.diff(run.value).min() >= -1e-10
    assert run.value[-1] > run.value[0] + 0.1


def test_noisy_q_obeys_the_quasi_monotone_bound(J, small):
    delta = 0.5
    run = J.run_pmd(small, "l2", np.full(N_ITER, 1.0), noise=delta, seed=3)
    assert np.all(run.q_error <= delta) and run.q_error.min() > 0.5 * delta
    drop = np.diff(run.value)
    assert drop.min() < 0  # the noise does make some step worse ...
    assert np.all(drop >= J.quasi_monotone_bound(run, small.gamma) - 1e-10)  # ... but never beyond (3)


def test_vmap_over_configurations_equals_one_by_one(J):
    # the shape and length of ``small``: the single runs reuse the other tests' compilations
    mdps = [G.tabular_model(G.random_config(s, **SMALL)) for s in range(3)]
    etas = np.full(N_ITER, 0.7)
    for pot in ("negentropy", "l2"):
        batch = J.run_pmd_batch(mdps, pot, etas)
        assert batch.value.shape == (3, N_ITER + 1) and batch.policy.shape == (3, 48, 5)
        for i, m in enumerate(mdps):
            one = J.run_pmd(m, pot, etas)
            np.testing.assert_allclose(batch.value[i], one.value, atol=1e-12)
            np.testing.assert_allclose(batch.policy[i], one.policy, atol=1e-12)
            np.testing.assert_allclose(batch.policy_step[i], one.policy_step, atol=1e-12)


def test_jax_pmd_leaves_the_global_precision_alone(J, small):
    import jax
    import jax.numpy as jnp

    before = jax.config.jax_enable_x64
    J.run_pmd(small, "l2", np.full(N_ITER, 0.1))
    assert jax.config.jax_enable_x64 == before
    if not before:
        assert jnp.zeros(1).dtype == jnp.float32


def test_pmd_scan_runs_in_float32_outside_x64(J, small):
    import jax
    import jax.numpy as jnp

    etas = np.full(N_ITER, 0.5)
    ref = J.run_pmd(small, "negentropy", etas)
    f32 = lambda a: jnp.asarray(a, dtype=jnp.float32)  # noqa: E731
    with jax.enable_x64(False):
        run = J.pmd_scan(f32(small.P), f32(small.r), f32(small.mu), f32(small.gamma), f32(etas),
                         f32(T.uniform_policy(small)), jax.random.key(0), potential="negentropy")
        assert run.value.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(run.value), ref.value, rtol=1e-4, atol=1e-4)
