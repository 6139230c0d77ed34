"""Finite MDPs with exact evaluation, and tabular policy mirror descent (AMPO chapter, sections 3-4).

Sign convention: rewards are maximised. V^pi(s) = E[sum_t gamma^t r(s_t, a_t) | s_0 = s] (L5540) and
the policy moves along +Q. The thesis's "projected Q-descent" (Example 3.6) is, in this convention,
projected Q-ascent pi <- Proj(pi + eta Q): Xiao (2022) minimises costs.

Tabular AMPO with exact Q. With f_theta(s, a) = theta_{s,a} and exact Q^t, Line 1 of Algorithm 1
(L5640-5657) is solved with zero error by f^{t+1} = Q^t + eta_t^-1 grad h(pi^t), so Line 2 is

    pi^{t+1}_s = Proj^h(grad h*(eta_t Q^t_s + grad h(pi^t_s)))   for every state s,

the policy mirror descent step. grad h(pi^t) is carried as the mirror coordinates
y^t = max(x^{t-1} + lambda^t, phi^-1(0)) of the previous projection (App. C.2, the identity behind
eq. (14)), which is exact where pi^t has zeros or underflows. Everything here is NumPy float64.

NPG (pi^{t+1} ∝ pi^t exp(eta_t Q^t)) and projected Q-ascent are written separately, from their own
formulas, as references for Examples 3.7 and 3.6.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from ..errors import ConfigError, InputError
from .projections import as_potential, bregman_divergence, mirror_coordinates, project


@dataclass(frozen=True)
class TabularMDP:
    """P[s, a, s'] transition probabilities, r[s, a] rewards, discount gamma, start distribution mu[s].

    The theory (Theorem 4.3's bounds) assumes r in [0, 1], so that 0 <= V <= 1/(1 - gamma)."""

    P: np.ndarray
    r: np.ndarray
    gamma: float
    mu: np.ndarray

    def __post_init__(self):
        P, r, mu = (np.asarray(a, dtype=np.float64) for a in (self.P, self.r, self.mu))
        if P.ndim != 3 or P.shape[0] != P.shape[2]:
            raise InputError(f"P must have shape (S, A, S), got {P.shape}")
        if r.shape != P.shape[:2]:
            raise InputError(f"r must have shape (S, A) = {P.shape[:2]}, got {r.shape}")
        if mu.shape != (P.shape[0],):
            raise InputError(f"mu must have shape (S,) = ({P.shape[0]},), got {mu.shape}")
        if np.any(P < 0) or not np.allclose(P.sum(-1), 1.0, atol=1e-12):
            raise InputError("every P[s, a, :] must be a probability distribution (non-negative, sum 1)")
        if np.any(mu < 0) or not math.isclose(mu.sum(), 1.0, abs_tol=1e-12):
            raise InputError("mu must be a probability distribution over states (non-negative, sum 1)")
        if not 0.0 <= self.gamma < 1.0:
            raise ConfigError(f"gamma must be in [0, 1), got {self.gamma!r}")
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "mu", mu)

    @property
    def n_states(self) -> int:
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        return self.P.shape[1]


def random_mdp(n_states: int, n_actions: int, *, gamma: float = 0.9, seed: int = 0,
               branching: int | None = None) -> TabularMDP:
    """A random MDP: r ~ U[0, 1], each P[s, a, :] Dirichlet(1) over ``branching`` random next states
    (all states when None), mu uniform."""
    if n_states < 1 or n_actions < 1:
        raise ConfigError(f"need n_states, n_actions >= 1, got {n_states}, {n_actions}")
    k = n_states if branching is None else int(branching)
    if not 1 <= k <= n_states:
        raise ConfigError(f"branching must be in [1, n_states = {n_states}], got {branching!r}")
    rng = np.random.default_rng(seed)
    P = np.zeros((n_states, n_actions, n_states))
    for s in range(n_states):
        for a in range(n_actions):
            nxt = rng.choice(n_states, size=k, replace=False)
            P[s, a, nxt] = rng.dirichlet(np.ones(k))
    r = rng.uniform(0.0, 1.0, size=(n_states, n_actions))
    return TabularMDP(P, r, gamma, np.full(n_states, 1.0 / n_states))


def uniform_policy(mdp: TabularMDP) -> np.ndarray:
    return np.full((mdp.n_states, mdp.n_actions), 1.0 / mdp.n_actions)


def exact_values(xp, P, r, gamma, pi):
    """Exact (V, Q) of pi: V = (I - gamma P_pi)^-1 r_pi, Q = r + gamma P V (L10622-10625), for a kernel
    P (S, A, S) and rewards r (S, A, ...) with any trailing axes (one value per agent: (S, A, K)).
    ``xp``: numpy, or jax.numpy inside traced code (``pmd_jax.evaluate``)."""
    P_pi = xp.einsum("sa,sat->st", pi, P)
    r_pi = xp.einsum("sa,sa...->s...", pi, r)
    V = xp.linalg.solve(xp.eye(P.shape[0], dtype=P.dtype) - gamma * P_pi, r_pi)
    return V, r + gamma * xp.einsum("sat,t...->sa...", P, V)


def policy_evaluation(mdp: TabularMDP, pi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact (V, Q) of pi on ``mdp`` (``exact_values``); ``pi`` must be a policy (``check_policy``)."""
    return exact_values(np, mdp.P, mdp.r, mdp.gamma, check_policy(mdp, pi))


def visitation(mdp: TabularMDP, pi: np.ndarray, mu: np.ndarray | None = None) -> np.ndarray:
    """Discounted state visitation d^pi_mu = (1 - gamma) mu^T (I - gamma P_pi)^-1 (eq. (2), L5570).

    ``mu`` defaults to ``mdp.mu``; a (K, S) array gives one distribution per row (the identity: one
    per start state)."""
    mu = mdp.mu if mu is None else np.asarray(mu, dtype=np.float64)
    P_pi = np.einsum("sa,sat->st", check_policy(mdp, pi), mdp.P)
    M = np.linalg.inv(np.eye(mdp.n_states) - mdp.gamma * P_pi)
    return (1.0 - mdp.gamma) * mu @ M


def value_iteration(mdp: TabularMDP, *, tol: float = 1e-13, max_iter: int = 100_000):
    """(V*, Q*, pi*) by value iteration V <- max_a r + gamma P V until the sup-norm step is below
    ``tol``; pi* is greedy (first maximiser) and (V*, Q*) are its exact values."""
    V = np.zeros(mdp.n_states)
    for _ in range(max_iter):
        Q = mdp.r + mdp.gamma * mdp.P @ V
        V_new = Q.max(axis=1)
        done = np.max(np.abs(V_new - V)) <= tol
        V = V_new
        if done:
            break
    else:
        raise ConfigError(f"value iteration did not reach tol={tol} in {max_iter} iterations; raise max_iter")
    Q = mdp.r + mdp.gamma * mdp.P @ V
    pi = np.zeros_like(Q)
    pi[np.arange(mdp.n_states), Q.argmax(axis=1)] = 1.0
    # The greedy policy is optimal once tol is below its action gaps; evaluating it exactly removes
    # value iteration's remaining error (gamma tol / (1 - gamma)) from V* - V^t.
    V, Q = policy_evaluation(mdp, pi)
    return V, Q, pi


# --------------------------------------------------------------------------------------------------
# Step sizes (Theorem 4.3, L6121-6160)
# --------------------------------------------------------------------------------------------------

def step_sizes(kind: str, eta0: float, n_steps: int, nu: float | None = None) -> np.ndarray:
    """eta_0 .. eta_{n_steps - 1}.

    ``constant``: eta_t = eta0 (non-decreasing: the sublinear part of Theorem 4.3).
    ``geometric``: eta_{t+1} = eta_t nu / (nu - 1), the smallest schedule satisfying (18), for a
    distribution-mismatch coefficient nu > 1 of (A3) (e.g. ``mismatch_bound``)."""
    if not eta0 > 0:
        raise ConfigError(f"eta0 must be > 0, got {eta0!r}")
    if kind == "constant":
        return np.full(n_steps, float(eta0))
    if kind == "geometric":
        if nu is None or not nu > 1:
            raise ConfigError(f"geometric step sizes need nu > 1 (eq. (18) grows eta by nu/(nu-1)), got {nu!r}")
        return eta0 * (nu / (nu - 1.0)) ** np.arange(n_steps)
    raise ConfigError(f"unknown step-size schedule {kind!r}; use 'constant' or 'geometric'")


def mismatch_bound(mdp: TabularMDP, pi_star: np.ndarray) -> float:
    """nu = max_s d*_mu(s) / ((1 - gamma) mu(s)): a valid (A3) coefficient for every policy sequence,
    since d^t_mu >= (1 - gamma) mu (L6095-6105). Needs mu > 0 everywhere."""
    if np.any(mdp.mu <= 0):
        raise InputError("mismatch_bound needs mu(s) > 0 for every state")
    return float(np.max(visitation(mdp, pi_star) / ((1.0 - mdp.gamma) * mdp.mu)))


def measured_mismatch(mdp: TabularMDP, pi_star: np.ndarray, policies: Sequence[np.ndarray]) -> float:
    """sup_t sup_s d*_mu(s) / d^t_mu(s) over the given policies: the smallest nu for which (A3) holds."""
    d_star = visitation(mdp, pi_star)
    return float(max(np.max(d_star / visitation(mdp, p)) for p in policies))


def initial_divergence(mdp: TabularMDP, potential, pi_star: np.ndarray, pi0: np.ndarray) -> float:
    """D*_0 = E_{s ~ d*_mu} D_h(pi*_s, pi0_s) (the definition before Theorem 4.3)."""
    pot = as_potential(potential)
    return float(visitation(mdp, pi_star) @ bregman_divergence(pi_star, pi0, pot))


def sublinear_bound(n: np.ndarray, *, gamma: float, d0: float, eta0: float, nu: float) -> np.ndarray:
    """Theorem 4.3, non-decreasing eta, exact Q (eps_approx = 0):
    V*(mu) - (1/T) sum_{t<T} V^t(mu) <= (1/T) (D*_0 / ((1 - gamma) eta_0) + nu / (1 - gamma))."""
    n = np.asarray(n, dtype=np.float64)
    return (d0 / ((1.0 - gamma) * eta0) + nu / (1.0 - gamma)) / n


def linear_bound(n: np.ndarray, *, gamma: float, d0: float, eta0: float, nu: float) -> np.ndarray:
    """Theorem 4.3 under (18), exact Q: V*(mu) - V^T(mu) <= (1 - 1/nu)^T (1 + D*_0/(eta_0 (nu - 1))) / (1 - gamma)."""
    n = np.asarray(n, dtype=np.float64)
    return (1.0 - 1.0 / nu) ** n * (1.0 + d0 / (eta0 * (nu - 1.0))) / (1.0 - gamma)


# --------------------------------------------------------------------------------------------------
# Policy mirror descent and its references
# --------------------------------------------------------------------------------------------------

class PMDTrace(NamedTuple):
    """A run: ``policies`` (T+1, S, A) pi^0..pi^T, ``values`` (T+1, S) V^t, ``q_values`` (T+1, S, A),
    ``mirror`` (T+1, S, A) grad h(pi^t) (None for the references), ``lam`` (T, S) lambda^{t+1} (of
    the shifted x of ``pmd_step``)."""

    policies: np.ndarray
    values: np.ndarray
    q_values: np.ndarray
    mirror: np.ndarray | None
    lam: np.ndarray | None


def check_policy(mdp: TabularMDP, pi, what: str = "pi") -> np.ndarray:
    """``pi`` as a float64 policy of ``mdp``: shape (S, A), finite, non-negative, rows summing to 1
    (to 1e-8); anything else is an ``InputError`` naming the first bad row (a non-policy would give
    values and iterates that mean nothing, or NaN, without an error)."""
    pi = np.asarray(pi, dtype=np.float64)
    shape = (mdp.n_states, mdp.n_actions)
    if pi.shape != shape:
        raise InputError(f"{what} must be a policy of shape {shape} (states x actions), got shape {pi.shape}")
    if not np.isfinite(pi).all():
        s = int(np.argwhere(~np.isfinite(pi))[0, 0])
        raise InputError(f"{what}: row {s} has a non-finite entry ({pi[s].tolist()}); a policy's rows are "
                         f"probability vectors")
    if (pi < 0).any():
        s = int(np.argwhere(pi < 0)[0, 0])
        raise InputError(f"{what}: row {s} has a negative probability ({pi[s].tolist()}); a policy's rows are "
                         f"probability vectors")
    sums = pi.sum(-1)
    if not np.allclose(sums, 1.0, rtol=0.0, atol=1e-8):
        s = int(np.argmax(np.abs(sums - 1.0)))
        raise InputError(f"{what}: row {s} sums to {sums[s]!r}, not 1; normalise each state's row "
                         f"(pi / pi.sum(-1, keepdims=True))")
    return pi


def _check_run(mdp, etas, pi0):
    etas = np.asarray(etas, dtype=np.float64)
    if etas.ndim != 1 or np.any(~(etas > 0)):
        raise ConfigError("step sizes must be a 1-D sequence of positive numbers (see step_sizes)")
    pi0 = uniform_policy(mdp) if pi0 is None else check_policy(mdp, pi0, "pi0")
    return etas, pi0


def pmd_step(y: np.ndarray, q: np.ndarray, eta: float, potential, *, method: str = "auto", n_iter=None):
    """One tabular AMPO / PMD step from mirror coordinates y = grad h(pi^t):
    x = eta Q^t + y, pi^{t+1} = Proj^h(grad h*(x)); returns (pi^{t+1}, grad h(pi^{t+1}), lambda).

    Q is shifted by its per-state maximum first: the projection ignores a constant per state
    (lambda absorbs it), and without the shift x + lambda would cancel two numbers of size
    eta max Q, which loses all digits once geometric step sizes reach 1e12. The returned lambda
    is therefore that of x = eta (Q - max_a Q) + y."""
    pot = as_potential(potential)
    x = eta * (q - q.max(axis=-1, keepdims=True)) + y
    out = project(x, pot, method=method, n_iter=n_iter)
    return out.pi, mirror_coordinates(x, out.lam, pot), out.lam


def policy_mirror_descent(mdp: TabularMDP, potential, etas, *, pi0=None, method: str = "auto",
                          n_iter: int | None = None) -> PMDTrace:
    """Tabular AMPO with exact Q (Algorithm 1 with f_theta = theta_{s,a}, A1 with eps_approx = 0):
    pi^{t+1}_s = Proj^h(grad h*(eta_t Q^t_s + grad h(pi^t_s))) for t = 0 .. len(etas) - 1."""
    pot = as_potential(potential)
    etas, pi = _check_run(mdp, etas, pi0)
    y = pot.phi_inv(pi)
    pis, Vs, Qs, ys, lams = [pi], [], [], [y], []
    for eta in etas:
        V, Q = policy_evaluation(mdp, pi)
        Vs.append(V)
        Qs.append(Q)
        pi, y, lam = pmd_step(y, Q, eta, pot, method=method, n_iter=n_iter)
        pis.append(pi)
        ys.append(y)
        lams.append(lam)
    V, Q = policy_evaluation(mdp, pi)
    Vs.append(V)
    Qs.append(Q)
    return PMDTrace(np.stack(pis), np.stack(Vs), np.stack(Qs), np.stack(ys), np.stack(lams))


def npg(mdp: TabularMDP, etas, *, pi0=None) -> PMDTrace:
    """Tabular NPG with softmax policies (Example 3.7): pi^{t+1}(a|s) ∝ pi^t(a|s) exp(eta_t Q^t(s, a)),
    in log space."""
    etas, pi = _check_run(mdp, etas, pi0)
    with np.errstate(divide="ignore"):
        logp = np.log(pi)
    pis, Vs, Qs = [pi], [], []
    for eta in etas:
        V, Q = policy_evaluation(mdp, pi)
        Vs.append(V)
        Qs.append(Q)
        z = logp + eta * Q
        m = z.max(axis=1, keepdims=True)
        logp = z - m - np.log(np.exp(z - m).sum(axis=1, keepdims=True))
        pi = np.exp(logp)
        pis.append(pi)
    V, Q = policy_evaluation(mdp, pi)
    Vs.append(V)
    Qs.append(Q)
    return PMDTrace(np.stack(pis), np.stack(Vs), np.stack(Qs), None, None)


def _simplex_projection_michelot(v: np.ndarray) -> np.ndarray:
    """Euclidean projection of each row onto the simplex by Michelot's (1986) fixed point: drop the
    coordinates below the current threshold until none is dropped (at most |A| rounds). Written
    apart from ``projections.project_euclidean`` (sorting) so the two check each other."""
    out = np.empty_like(v)
    for i, row in enumerate(v):
        keep = np.ones(row.shape, dtype=bool)
        while True:
            tau = (row[keep].sum() - 1.0) / keep.sum()
            new = row > tau
            if np.array_equal(new, keep):
                break
            keep = new
        out[i] = np.maximum(row - tau, 0.0)
    return out


def projected_q_ascent(mdp: TabularMDP, etas, *, pi0=None) -> PMDTrace:
    """Projected Q-ascent (Xiao 2022, the thesis's eq. (39), L7700): pi^{t+1}_s = Proj_simplex(pi^t_s + eta_t Q^t_s)."""
    etas, pi = _check_run(mdp, etas, pi0)
    pis, Vs, Qs = [pi], [], []
    for eta in etas:
        V, Q = policy_evaluation(mdp, pi)
        Vs.append(V)
        Qs.append(Q)
        pi = _simplex_projection_michelot(pi + eta * Q)
        pis.append(pi)
    V, Q = policy_evaluation(mdp, pi)
    Vs.append(V)
    Qs.append(Q)
    return PMDTrace(np.stack(pis), np.stack(Vs), np.stack(Qs), None, None)
