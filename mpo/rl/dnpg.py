"""Decentralized natural policy gradient (thesis chapter 2, Algorithms 1 and 2) and its centralized twin.

The policy class is Appendix B's (L2600-2700) cut at radius r (Assumption 4.3): agent k acts on the
states of its r-hop neighbourhood only,

    f_k(s, a_k) = sum_{r'=0..r} alpha_{r'} theta_{k, r'}[s_{N^{r'}_k}, a_k],    pi_k(a_k | s) = softmax_a f_k(s, a),

one table per radius r' (rows indexed by the neighbourhood's joint state). Its compatible features are
phi_k(s, a_k) = grad_{theta_k} log pi_k(a_k | s): for each r', alpha_{r'} (e_{row, a_k} - pi_k(. | s) on that row).

Algorithm 1 (L2200-2216), for every agent k at once:

    w_k = argmin_{||w|| <= W} E_{(s, a) ~ d^(t)} [(A_k(s, a) - phi_k(s, a_k) . w)^2]    (the localized loss (9))
    theta_k <- theta_k + eta / (1 - gamma) * w_k

``advantages='exact'`` (small K): A_k from the enumerated global model, d^(t) = d^{pi_t}_nu exactly, the
regression solved exactly (pseudo-inverse, then projected gradient descent onto the ball when the
minimum-norm solution is longer than W). Because phi_k depends on (s, a) only through (s_{N^r_k}, a_k),
regressing A_k gives the same minimiser as regressing its conditional mean given (s_{N^r_k}, a_{N^r_k})
under d, i.e. the localized advantage of (9).

``advantages='sampled'`` (any K): Algorithm 2 (L2457-2505) draws (s, a) ~ d^(t) with one global
geometric clock and returns A_hat_k = 2 (Q_hat_k - V_hat_k) for every agent; each agent then runs
projected SGD on its own samples with Corollary 5.2's step (L2410-2455)
alpha = W / (8 B (B W + 1/(1 - gamma)) sqrt N) and keeps the average iterate. All agents and samples
are vmapped and one iteration is one jitted program, so the cost per agent does not grow with K.

``centralized=True`` is Section 3's NPG on the same policy class: one regression of the global advantage
A = (1/K) sum_k A_k on the concatenated features (the proof's 1/K-scaled form, L4061-4080), ball radius
sqrt(K) W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpo.errors import ConfigError

from .networked import GlobalModel, NetworkedMDP


# -- the localized policy class (Appendix B) ---------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PolicyClass:
    """Where each agent's parameters live: a flat vector of length ``dim`` per agent.

    For radius term r' (0..radius), ``members[r']`` (K, m) lists N^{r'}_k (``mask`` False on padding), the
    table has n_states^m rows of n_actions entries, starting at ``offsets[r']``.
    """

    radius: int
    alphas: tuple[float, ...]
    n_states: int
    n_actions: int
    members: tuple[np.ndarray, ...]
    masks: tuple[np.ndarray, ...]
    offsets: tuple[int, ...]
    dim: int

    @property
    def feature_bound(self) -> float:
        """B with ||grad log pi_k|| <= B: ||e_a - pi||^2 <= 2 for each term, so B = sqrt(2 sum alpha^2)."""
        return math.sqrt(2.0 * sum(a * a for a in self.alphas))


def policy_class(mdp: NetworkedMDP, radius: int, alphas=None) -> PolicyClass:
    if radius < 0:
        raise ConfigError(f"policy radius must be >= 0, got {radius}")
    alphas = tuple(float(a) for a in (alphas if alphas is not None else [1.0] * (radius + 1)))
    if len(alphas) != radius + 1 or min(alphas) < 0:
        raise ConfigError(f"alphas: expected {radius + 1} non-negative numbers (alpha_0..alpha_r, Appendix B), "
                          f"got {list(alphas)}")
    members, masks, offsets, dim = [], [], [], 0
    for r in range(radius + 1):
        m, mask = mdp.graph.neighbourhood(r)
        members.append(m)
        masks.append(mask)
        offsets.append(dim)
        dim += mdp.n_states ** m.shape[1] * mdp.n_actions
    return PolicyClass(radius, alphas, mdp.n_states, mdp.n_actions, tuple(members), tuple(masks), tuple(offsets), dim)


def positions(pc: PolicyClass, s, xp=np):
    """Parameter positions used at global state(s) ``s`` (..., K): (..., K, R, n_actions), R = radius + 1."""
    out = []
    for r in range(pc.radius + 1):
        m = pc.members[r].shape[1]
        digits = xp.where(xp.asarray(pc.masks[r]), s[..., xp.asarray(pc.members[r])], 0)  # (..., K, m)
        weights = xp.asarray(pc.n_states ** np.arange(m - 1, -1, -1))
        row = (digits * weights).sum(-1)  # (..., K)
        out.append(pc.offsets[r] + row[..., None] * pc.n_actions + xp.arange(pc.n_actions))
    return xp.stack(out, axis=-2)


def _gather(theta, pos, xp):
    """theta[k, pos[..., k, r, a]] for theta (K, dim)."""
    k = theta.shape[0]
    return theta[xp.arange(k).reshape((k, 1, 1)), pos]


def local_logits(pc: PolicyClass, theta, pos, xp=np):
    """f_k(s, .) = sum_r alpha_r theta_k[row_r, .]: (..., K, n_actions)."""
    alphas = xp.asarray(pc.alphas).reshape((-1, 1))
    return (alphas * _gather(theta, pos, xp)).sum(-2)


def softmax(x, xp=np):
    z = x - x.max(-1, keepdims=True)
    e = xp.exp(z)
    return e / e.sum(-1, keepdims=True)


def feature_dot(pc: PolicyClass, w, pos, probs, a, xp=np):
    """phi_k(s, a_k) . w_k for every agent: (..., K). ``probs`` (..., K, nA), ``a`` (..., K)."""
    alphas = xp.asarray(pc.alphas)
    rows = _gather(w, pos, xp)  # (..., K, R, nA)
    taken = xp.take_along_axis(rows, xp.broadcast_to(a[..., None, None], rows.shape[:-1] + (1,)), axis=-1)[..., 0]
    expected = (rows * probs[..., None, :]).sum(-1)
    return ((taken - expected) * alphas).sum(-1)


def dense_features(pc: PolicyClass, pos, probs, a) -> np.ndarray:
    """phi_k(s, a_k) as dense vectors (..., K, dim) in numpy (for the exact solve on small networks)."""
    lead = np.broadcast_shapes(pos.shape[:-2], probs.shape[:-1], np.shape(a))
    pos = np.broadcast_to(pos, lead + pos.shape[-2:])
    probs = np.broadcast_to(probs, lead + probs.shape[-1:])
    out = np.zeros(lead + (pc.dim,))
    onehot = np.eye(pc.n_actions)[np.broadcast_to(a, lead)]  # (..., K, nA)
    for r, alpha in enumerate(pc.alphas):
        vals = alpha * (onehot - probs)
        np.put_along_axis(out, pos[..., r, :], vals, axis=-1)
    return out


def uniform_parameters(mdp: NetworkedMDP, pc: PolicyClass) -> np.ndarray:
    """theta = 0: every agent's policy is uniform (Theorem 5.1's start, pi^(0) uniform)."""
    return np.zeros((mdp.n_agents, pc.dim))


def corollary_step_size(w_radius: float, bound: float, gamma: float, n_samples: int) -> float:
    """Corollary 5.2: alpha = W / (8 B (B W + 1/(1 - gamma)) sqrt N)."""
    return w_radius / (8.0 * bound * (bound * w_radius + 1.0 / (1.0 - gamma)) * math.sqrt(n_samples))


def statistical_error_bound(w_radius: float, bound: float, gamma: float, n_samples: int) -> float:
    """Corollary 5.2: eps_stat <= 8 B W (B W + 1/(1 - gamma)) / sqrt N."""
    return 8.0 * bound * w_radius * (bound * w_radius + 1.0 / (1.0 - gamma)) / math.sqrt(n_samples)


def theorem_step_size(n_actions: int, n_agents: int, w_radius: float, iterations: int, smoothness: float) -> float:
    """Theorem 5.1's eta = sqrt(2 log|A_k| / (delta K W^2 T)) (L2331)."""
    return math.sqrt(2.0 * math.log(n_actions) / (smoothness * n_agents * w_radius**2 * iterations))


# -- exact advantages (small networks) ---------------------------------------------------------------------


def _ball(w, radius):
    n = np.linalg.norm(w)
    return w if n <= radius else w * (radius / n)


def solve_ball_least_squares(sigma: np.ndarray, b: np.ndarray, radius: float, iters: int = 2000) -> np.ndarray:
    """argmin_{||w|| <= radius} w' sigma w - 2 b' w: the minimum-norm solution if it fits in the ball,
    otherwise projected gradient descent from its projection (step 1 / (2 lambda_max))."""
    w = np.linalg.pinv(sigma, rcond=1e-10, hermitian=True) @ b
    if np.linalg.norm(w) <= radius:
        return w
    w = _ball(w, radius)
    step = 1.0 / (2.0 * max(np.linalg.eigvalsh(sigma).max(), 1e-12))
    for _ in range(iters):
        w = _ball(w - step * 2.0 * (sigma @ w - b), radius)
    return w


def exact_iteration(model: GlobalModel, pc: PolicyClass, theta: np.ndarray, eta: float, w_radius: float,
                    centralized: bool = False) -> tuple[np.ndarray, dict]:
    """One step of Algorithm 1 (or centralized NPG) with exact advantages and an exact regression."""
    mdp = model.mdp
    k = mdp.n_agents
    pos = positions(pc, model.states)  # (S, K, R, nA)
    probs = softmax(local_logits(pc, theta, pos))  # (S, K, nA)
    ev = model.evaluate(model.joint_policy(probs))
    adv = ev["q"] - ev["v"][:, None, :]  # (S, A, K)
    d = ev["d"]
    acts = model.actions  # (A, K)
    w = np.zeros_like(theta)
    fit = np.zeros(k)
    if centralized:
        # one regression over the concatenated features of all agents, target (1/K) sum_k A_k, radius sqrt(K) W
        phi = dense_features(pc, pos[:, None], probs[:, None], acts[None]).reshape(d.size, k * pc.dim)
        target = adv.mean(2).reshape(-1)
        sigma = phi.T @ (d.reshape(-1, 1) * phi) / k**2
        b = phi.T @ (d.reshape(-1) * target) / k
        w = solve_ball_least_squares(sigma, b, math.sqrt(k) * w_radius).reshape(k, pc.dim) / k
        resid = target - phi @ w.reshape(-1)
        fit[:] = float((d.reshape(-1) * resid**2).sum())
    else:
        for agent in range(k):
            # phi_k depends on (s, a) through (s_{N^r_k}, a_k) only: aggregate d and d * A_k over those groups
            row = (pos[:, agent, -1, 0] - pc.offsets[-1]) // pc.n_actions  # the largest-radius row, (S,)
            group = row[:, None] * pc.n_actions + acts[None, :, agent]  # (S, A)
            n_groups = pc.n_states ** pc.members[-1].shape[1] * pc.n_actions
            weight = np.bincount(group.ravel(), d.ravel(), n_groups)
            wadv = np.bincount(group.ravel(), (d * adv[:, :, agent]).ravel(), n_groups)
            first = np.full(n_groups, -1)
            first[group.ravel()[::-1]] = np.arange(group.size)[::-1] // acts.shape[0]  # a state of each group
            seen = weight > 0
            s_idx = first[seen]
            a_k = (np.flatnonzero(seen) % pc.n_actions)
            phi = dense_features(pc, pos[s_idx, agent], probs[s_idx, agent], a_k)  # (G, dim)
            sigma = phi.T @ (weight[seen, None] * phi)
            b = phi.T @ wadv[seen]
            w[agent] = solve_ball_least_squares(sigma, b, w_radius)
            # E_d[(A_k - phi . w)^2] = E_d[A_k^2] - 2 b . w + w' sigma w
            fit[agent] = float((d * adv[:, :, agent] ** 2).sum() - 2 * b @ w[agent] + w[agent] @ sigma @ w[agent])
    new_theta = theta + eta / (1.0 - mdp.gamma) * w
    return new_theta, {"value": ev["value"], "fit_error": float(fit.max()), "w_norm": float(np.linalg.norm(w, axis=1).max())}


def exact_value(model: GlobalModel, pc: PolicyClass, theta: np.ndarray) -> float:
    pos = positions(pc, model.states)
    return model.evaluate(model.joint_policy(softmax(local_logits(pc, theta, pos))))["value"]


# -- sampled advantages (Algorithm 2) in JAX ------------------------------------------------------------------


def make_sampled_iteration(mdp: NetworkedMDP, pc: PolicyClass, n_samples: int, eta: float, w_radius: float,
                           sgd_step: float | None = None, centralized: bool = False):
    """A jitted ``iteration(key, theta) -> (theta, metrics)``: N samples from Algorithm 2, projected SGD
    per agent (or jointly when ``centralized``), the NPG step. ``sgd_step`` None is Corollary 5.2's."""
    import jax
    import jax.numpy as jnp

    k, na, g = mdp.n_agents, mdp.n_actions, mdp.gamma
    bound = pc.feature_bound * (math.sqrt(k) if centralized else 1.0)
    radius = w_radius * (math.sqrt(k) if centralized else 1.0)
    lr = sgd_step if sgd_step is not None else corollary_step_size(radius, bound, g, n_samples)
    sample = make_sampler(mdp, pc)
    alphas = jnp.asarray(pc.alphas)

    def project(w):
        if not math.isfinite(radius):
            return w
        n = jnp.sqrt((w * w).sum())
        return w * jnp.minimum(1.0, radius / jnp.maximum(n, 1e-30))

    def sgd_agent(pos, probs, a, adv):
        """Projected SGD of agent k on its N samples: pos (N, R, nA), probs (N, nA), a (N,), adv (N,)."""
        def step(carry, x):
            w, total = carry
            p, pr, ak, target = x
            grad_dir = alphas[:, None] * (jax.nn.one_hot(ak, na) - pr)[None, :]  # (R, nA): phi's nonzeros
            pred = (w[p] * grad_dir).sum()
            w = project(w.at[p].add(lr * 2.0 * (target - pred) * grad_dir))
            return (w, total + w), None

        (w, total), _ = jax.lax.scan(step, (jnp.zeros(pc.dim), jnp.zeros(pc.dim)), (pos, probs, a, adv))
        return total / pos.shape[0]

    def sgd_joint(pos, probs, a, adv):
        """Centralized: w (K, dim), target mean_k A_k, prediction (1/K) sum_k phi_k . w_k (as in the proof)."""
        def step(carry, x):
            w, total = carry
            p, pr, ak, target = x  # (K, R, nA), (K, nA), (K,), (K,)
            grad_dir = alphas[None, :, None] * (jax.nn.one_hot(ak, na) - pr)[:, None, :]  # (K, R, nA)
            rows = w[jnp.arange(k)[:, None, None], p]
            pred = (rows * grad_dir).sum() / k
            w = project(w.at[jnp.arange(k)[:, None, None], p].add(lr * 2.0 * (target.mean() - pred) * grad_dir / k))
            return (w, total + w), None

        zeros = jnp.zeros((k, pc.dim))
        (w, total), _ = jax.lax.scan(step, (zeros, zeros), (pos, probs, a, adv))
        return total / pos.shape[0]

    @jax.jit
    def iteration(key, theta):
        s, a, adv = sample(key, theta, n_samples)  # (N, K), (N, K), (N, K)
        pos = positions(pc, s, jnp)  # (N, K, R, nA)
        probs = jax.nn.softmax(local_logits(pc, theta, pos, jnp), -1)
        if centralized:
            w = sgd_joint(pos, probs, a, adv)
        else:
            w = jax.vmap(sgd_agent, in_axes=(1, 1, 1, 1))(pos, probs, a, adv)
        metrics = {"w_norm": jnp.sqrt((w * w).sum(-1)).max(), "adv_abs_mean": jnp.abs(adv).mean()}
        return theta + eta / (1.0 - g) * w, metrics

    iteration.sgd_step = lr
    return iteration


@dataclass(frozen=True)
class _Simulator:
    """The network in JAX: ``start``, ``act``, ``transition`` and ``reward`` on one global state (K,)."""

    start: object
    act: object
    transition: object
    reward: object


def _simulator(mdp: NetworkedMDP, pc: PolicyClass) -> _Simulator:
    import jax
    import jax.numpy as jnp

    k, ns = mdp.n_agents, mdp.n_states
    log_kernel = jnp.log(jnp.asarray(mdp.kernel, jnp.float32))  # log 0 = -inf is never drawn
    reward = jnp.asarray(mdp.reward, jnp.float32)
    log_init = jnp.log(jnp.asarray(mdp.initial, jnp.float32))
    agents = jnp.arange(k)

    def start(key):
        return jax.random.categorical(key, jnp.broadcast_to(log_init, (k, ns)), axis=-1)

    def act(key, theta, s):
        return jax.random.categorical(key, local_logits(pc, theta, positions(pc, s, jnp), jnp), axis=-1)

    def transition(key, s, a):
        return jax.random.categorical(key, log_kernel[agents, s, a, mdp.neighbour_code(s, jnp)], axis=-1)

    return _Simulator(start, act, transition, lambda s, a: reward[agents, s, a])


def _rewards_until_stop(sim: _Simulator, gamma: float, key, theta, s, a):
    """sum_{t=0..T} r_k(s_t, a_t) from (s, a), T geometric (continue with probability gamma): an unbiased
    estimate of Q_k(s, a) for every agent, with no truncation."""
    import jax
    import jax.numpy as jnp

    def roll(carry):
        key, s, a, total, _ = carry
        key, kc, kt, ka = jax.random.split(key, 4)
        go = jax.random.uniform(kc) < gamma
        s2 = sim.transition(kt, s, a)
        a2 = sim.act(ka, theta, s2)
        return key, s2, a2, total + jnp.where(go, sim.reward(s2, a2), 0.0), go

    return jax.lax.while_loop(lambda c: c[4], roll, (key, s, a, sim.reward(s, a), jnp.bool_(True)))[3]


def make_sampler(mdp: NetworkedMDP, pc: PolicyClass):
    """Algorithm 2 as ``sample(key, theta, n) -> (s, a, adv)``, each (n, K): n independent draws, each with
    one global geometric clock shared by all agents (line 4: move on with probability gamma), one SampleQ
    coin (p = 1/2), and adv_k = 2 (Q_hat_k - V_hat_k) where only one of the two is non-zero. Q_hat starts
    with the sampled action, V_hat with a fresh one from pi (lines 8 and 10)."""
    import jax
    import jax.numpy as jnp

    sim, g = _simulator(mdp, pc), mdp.gamma

    def one(key, theta):
        k0, k1, k2, k3, k4, k5 = jax.random.split(key, 6)
        s0 = sim.start(k0)
        a0 = jax.random.randint(k1, (mdp.n_agents,), 0, mdp.n_actions)  # nu = mu x uniform actions

        def walk(carry):
            key, s, a, _ = carry
            key, kc, kt, ka = jax.random.split(key, 4)
            go = jax.random.uniform(kc) < g
            s2 = sim.transition(kt, s, a)
            return key, jnp.where(go, s2, s), jnp.where(go, sim.act(ka, theta, s2), a), go

        _, s_h, a_h, _ = jax.lax.while_loop(lambda c: c[3], walk, (k2, s0, a0, jnp.bool_(True)))
        sample_q = jax.random.uniform(k3) < 0.5
        a_first = jnp.where(sample_q, a_h, sim.act(k4, theta, s_h))
        total = _rewards_until_stop(sim, g, k5, theta, s_h, a_first)
        return s_h, a_h, 2.0 * jnp.where(sample_q, total, -total)

    def sample(key, theta, n):
        return jax.vmap(one, in_axes=(0, None))(jax.random.split(key, n), theta)

    return sample


def make_value_estimator(mdp: NetworkedMDP, pc: PolicyClass, n_rollouts: int):
    """A jitted ``estimate(key, theta) -> (mean, se)`` of V(mu) = mean_k E_mu V_k from ``n_rollouts``
    rollouts (start from mu, act with pi, sum the network's mean reward until a geometric stop)."""
    import jax
    import jax.numpy as jnp

    sim, g = _simulator(mdp, pc), mdp.gamma

    def one(key, theta):
        k0, k1, k2 = jax.random.split(key, 3)
        s = sim.start(k0)
        return _rewards_until_stop(sim, g, k2, theta, s, sim.act(k1, theta, s)).mean()

    @jax.jit
    def estimate(key, theta):
        x = jax.vmap(one, in_axes=(0, None))(jax.random.split(key, n_rollouts), theta)
        return x.mean(), x.std() / jnp.sqrt(n_rollouts)

    return estimate
