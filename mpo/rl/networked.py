"""Networked MDPs (thesis chapter 2, section 2): K agents on a graph, each with a local state and action.

    global state s = (s_1, ..., s_K), s_k in {0..n_states-1};  global action a = (a_1, ..., a_K)
    P(s' | s, a) = prod_k P_k(s'_k | s, a)                       (the agents move independently given (s, a))
    P_k(s'_k | s, a) = (1 - kappa) L_k(s'_k | s_k, a_k)          (a local kernel of its own state and action)
                     + kappa M_k(s'_k | s_k, a_k, s_{N_k \\ k})   (a kernel that also reads the neighbours' states)
    r(s, a) = (1/K) sum_k r_k(s_k, a_k),  r_k in [0, 1]

kappa is the strength of the coupling: kappa = 0 makes the agents independent (Remark 3.1). M_k reads
the neighbours' joint state (a random table, not an average), so the neighbours interact: with a
coupling linear in the neighbours' states (copying a random neighbour, say) the marginal laws would
evolve linearly, every V_k would be additive over agents and the optimal policy would ignore the
neighbours, which would leave nothing for the radius r to show.

The Dobrushin coefficients of Assumption 4.1 (thesis L1930-1951) are computed exactly from the tables,

    C_kj = sup TV(P_k(.|s, a), P_k(.|s~, a~)) over (s, a), (s~, a~) that differ only in agent j's components,
    rho(beta) = max_k sum_j e^{beta d(k, j)} C_kj,

so Proposition 4.6's decay constants (c, psi) = (gamma rho e^beta / (1 - gamma rho), e^-beta) are
known for every beta with gamma rho(beta) < 1.

Small networks (n_states^K * n_actions^K * n_states^K up to a few 10^7) are solved exactly by
enumeration in float64 (``GlobalModel``): the global kernel, V_k and Q_k of any policy, the optimal
value. Large ones are simulated (``mpo.rl.dnpg`` samples them in JAX).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mpo.errors import ConfigError

from .tabular import exact_values

MAX_EXACT_ENTRIES = 5 * 10**7  # the global kernel (S, A, S) in float64 above this would not fit comfortably


# -- graphs -------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Graph:
    """An undirected graph of K agents; ``adjacency`` is a symmetric (K, K) boolean matrix, no self loops."""

    adjacency: np.ndarray
    name: str = "graph"

    def __post_init__(self):
        a = np.asarray(self.adjacency, dtype=bool)
        if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 1:
            raise ConfigError(f"graph {self.name!r}: adjacency must be a square (K, K) matrix, got shape {a.shape}")
        if not (a == a.T).all():
            raise ConfigError(f"graph {self.name!r}: adjacency must be symmetric (an undirected graph)")
        a = a.copy()
        np.fill_diagonal(a, False)
        object.__setattr__(self, "adjacency", a)

    @property
    def n_agents(self) -> int:
        return self.adjacency.shape[0]

    @property
    def degree(self) -> np.ndarray:
        return self.adjacency.sum(1)

    @cached_property
    def distances(self) -> np.ndarray:
        """(K, K) shortest-path lengths (breadth first); unreachable pairs get K (farther than any path)."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import shortest_path

        d = shortest_path(csr_matrix(self.adjacency), unweighted=True, directed=False)
        d[~np.isfinite(d)] = self.n_agents
        return d.astype(np.int64)

    def neighbourhood(self, radius: int) -> tuple[np.ndarray, np.ndarray]:
        """N^r_k for every k: ``(members, mask)``, both (K, m) with m = max_k |N^r_k|. Row k lists the agents
        within distance ``radius`` of k in increasing order (k itself included), padded with k where
        ``mask`` is False (padding never changes an index, see ``local_index``)."""
        within = self.distances <= radius
        m = int(within.sum(1).max())
        members = np.repeat(np.arange(self.n_agents)[:, None], m, axis=1)
        mask = np.zeros((self.n_agents, m), dtype=bool)
        for k in range(self.n_agents):
            idx = np.flatnonzero(within[k])
            members[k, : idx.size], mask[k, : idx.size] = idx, True
        return members, mask


def ring(n_agents: int) -> Graph:
    """K agents on a cycle (K = 2: one edge; K = 1: a single agent)."""
    a = np.zeros((n_agents, n_agents), dtype=bool)
    for k in range(n_agents):
        if n_agents > 1:
            a[k, (k + 1) % n_agents] = a[(k + 1) % n_agents, k] = True
    return Graph(a, f"ring({n_agents})")


def grid(rows: int, cols: int) -> Graph:
    """A rows x cols lattice, 4-neighbours, no wrap-around; agent k = row * cols + col."""
    k = rows * cols
    a = np.zeros((k, k), dtype=bool)
    for i in range(rows):
        for j in range(cols):
            if i + 1 < rows:
                a[i * cols + j, (i + 1) * cols + j] = a[(i + 1) * cols + j, i * cols + j] = True
            if j + 1 < cols:
                a[i * cols + j, i * cols + j + 1] = a[i * cols + j + 1, i * cols + j] = True
    return Graph(a, f"grid({rows}x{cols})")


def from_edges(n_agents: int, edges) -> Graph:
    """Any graph from a list of (i, j) edges."""
    a = np.zeros((n_agents, n_agents), dtype=bool)
    for e in edges:
        if len(e) != 2 or not all(isinstance(v, (int, np.integer)) and 0 <= v < n_agents for v in e):
            raise ConfigError(f"edge {e!r}: expected a pair of agent indices in 0..{n_agents - 1}")
        i, j = e
        a[i, j] = a[j, i] = True
    return Graph(a, f"edges({n_agents})")


# -- the networked MDP ------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class NetworkedMDP:
    """K agents on ``graph``. ``kernel[k, s, a, n]`` is P_k(. | s_k = s, a_k = a, neighbours' states coded n):
    the neighbours of k are ``neighbours[k]`` (K, D) in increasing order, padded with k where ``mask`` is
    False; n = sum_i s_{neighbours[k, i]} n_states^(D-1-i) with padded digits 0. ``reward[k, s, a]`` is r_k."""

    graph: Graph
    kernel: np.ndarray  # (K, nS, nA, nS^D, nS), rows sum to 1: (1 - kappa) L_k + kappa M_k
    reward: np.ndarray  # (K, nS, nA), in [0, 1]
    kappa: float
    gamma: float
    initial: np.ndarray  # (nS,): each agent's start state is drawn from it independently (mu = its product)

    def __post_init__(self):
        k, ns, na, _, ns2 = self.kernel.shape
        if ns != ns2 or self.reward.shape != (k, ns, na) or k != self.graph.n_agents or self.initial.shape != (ns,):
            raise ConfigError(f"networked MDP: inconsistent shapes (kernel {self.kernel.shape}, reward "
                              f"{self.reward.shape}, {self.graph.n_agents} agents, initial {self.initial.shape})")
        if not 0.0 < self.gamma < 1.0:
            raise ConfigError(f"networked MDP: gamma must lie in (0, 1), got {self.gamma}")
        if self.reward.min() < 0 or self.reward.max() > 1:
            raise ConfigError("networked MDP: rewards must lie in [0, 1] (the chapter's setting, L1570)")

    n_agents = property(lambda self: self.kernel.shape[0])
    n_states = property(lambda self: self.kernel.shape[1])
    n_actions = property(lambda self: self.kernel.shape[2])

    @cached_property
    def neighbours(self) -> tuple[np.ndarray, np.ndarray]:
        """(K, D) neighbour lists (without k itself) and their mask; D = max degree (at least 1)."""
        k = self.n_agents
        width = max(int(self.graph.degree.max()), 1)
        members = np.repeat(np.arange(k)[:, None], width, axis=1)
        mask = np.zeros((k, width), dtype=bool)
        for i in range(k):
            js = np.flatnonzero(self.graph.adjacency[i])
            members[i, : js.size], mask[i, : js.size] = js, True
        return members, mask

    def neighbour_code(self, s, xp=np):
        """The code n of the neighbours' states for global state(s) ``s`` (..., K): (..., K)."""
        members, mask = self.neighbours
        digits = xp.where(xp.asarray(mask), s[..., xp.asarray(members)], 0)
        return (digits * xp.asarray(self.n_states ** np.arange(members.shape[1] - 1, -1, -1))).sum(-1)


def make_networked_mdp(graph: Graph, n_states: int = 2, n_actions: int = 2, kappa: float = 0.2,
                       gamma: float = 0.9, seed: int = 0, concentration: float = 1.0) -> NetworkedMDP:
    """Random kernels L_k, M_k (rows ~ Dirichlet(concentration)) and rewards r_k (~ U[0, 1]) from ``seed``;
    uniform start states. Every agent draws its own, so agents differ. M_k depends on the real neighbours'
    states only (padded digits of low-degree agents change nothing)."""
    if n_states < 2 or n_actions < 1:
        raise ConfigError(f"networked MDP: need n_states >= 2 and n_actions >= 1, got {n_states}, {n_actions}")
    if not 0.0 <= kappa <= 1.0:
        raise ConfigError(f"networked MDP: kappa must lie in [0, 1], got {kappa}")
    if not concentration > 0:
        raise ConfigError(f"networked MDP: concentration must be > 0, got {concentration}")
    rng = np.random.default_rng(seed)
    k = graph.n_agents
    width = max(int(graph.degree.max()), 1)
    local = rng.dirichlet(np.full(n_states, concentration), size=(k, n_states, n_actions))
    kernel = np.empty((k, n_states, n_actions, n_states**width, n_states))
    for i in range(k):
        deg = int(graph.degree[i])
        coupled = rng.dirichlet(np.full(n_states, concentration), size=(n_states, n_actions, n_states**deg))
        # padded digits come last in the code: repeat each real code n_states^(width - deg) times
        coupled = np.repeat(coupled, n_states ** (width - deg), axis=2)
        kernel[i] = (1 - kappa) * local[i][:, :, None, :] + kappa * coupled
    reward = rng.uniform(0.0, 1.0, size=(k, n_states, n_actions))
    return NetworkedMDP(graph, kernel, reward, float(kappa), float(gamma), np.full(n_states, 1.0 / n_states))


# -- Assumption 4.1 and Proposition 4.6 ------------------------------------------------------------------


def _max_tv_along(table: np.ndarray, axes: tuple[int, ...]) -> float:
    """max TV between rows (last axis) of ``table`` whose indices differ only on ``axes``."""
    moved = np.moveaxis(table, axes, tuple(range(len(axes))))
    rows = moved.reshape((int(np.prod(moved.shape[: len(axes)])), -1, moved.shape[-1]))  # (variants, rest, nS)
    tv = 0.5 * np.abs(rows[:, None] - rows[None, :]).sum(-1)
    return float(tv.max())


def dobrushin_matrix(mdp: NetworkedMDP) -> np.ndarray:
    """(K, K) C_kj of Assumption 4.1, exactly: own (state, action) for j = k, one neighbour's state for j != k."""
    k, ns, na = mdp.n_agents, mdp.n_states, mdp.n_actions
    members, mask = mdp.neighbours
    width = members.shape[1]
    c = np.zeros((k, k))
    for i in range(k):
        table = mdp.kernel[i].reshape((ns, na) + (ns,) * width + (ns,))
        c[i, i] = _max_tv_along(table, (0, 1))
        for p in np.flatnonzero(mask[i]):
            c[i, members[i, p]] = _max_tv_along(table, (2 + int(p),))
    return c


def rho(mdp: NetworkedMDP, beta: float) -> float:
    """rho(beta) = max_k sum_j e^{beta d(k, j)} C_kj (Assumption 4.1)."""
    return float((np.exp(beta * mdp.graph.distances) * dobrushin_matrix(mdp)).sum(1).max())


def decay_constants(mdp: NetworkedMDP, beta: float, xi: float = 0.0) -> dict:
    """Proposition 4.6 at ``beta``: (c, psi) for Q and (c', phi) for V (the latter needs Assumption 4.2's xi).
    A constant is inf where its condition (gamma rho < 1, gamma (rho + xi) < 1) fails."""
    g, p = mdp.gamma, rho(mdp, beta)
    c = g * p * math.exp(beta) / (1 - g * p) if g * p < 1 else math.inf
    cv = g * (p + xi) * math.exp(beta) / (1 - g * (p + xi)) if g * (p + xi) < 1 else math.inf
    return {"beta": beta, "rho": p, "c": c, "psi": math.exp(-beta), "c_v": cv, "phi": math.exp(-beta)}


def decay_bound(mdp: NetworkedMDP, r: int, xi: float = 0.0, which: str = "q",
                betas=np.linspace(0.0, 6.0, 601)) -> tuple[float, float]:
    """The smallest Proposition 4.6 bound on max |Q_k(s,a) - Q_k(s~,a~)| (``which='q'``: c psi^{r+1}) or on
    |V_k(s) - V_k(s~)| (``'v'``: c' phi^{r+1}) over a grid of beta, and the beta attaining it."""
    c = dobrushin_matrix(mdp)
    best = (math.inf, math.nan)
    for b in betas:
        p = float((np.exp(b * mdp.graph.distances) * c).sum(1).max()) + (xi if which == "v" else 0.0)
        if mdp.gamma * p < 1:
            bound = mdp.gamma * p * math.exp(b) / (1 - mdp.gamma * p) * math.exp(-b * (r + 1))
            if bound < best[0]:
                best = (bound, float(b))
    return best


# -- exact solution of small networks ---------------------------------------------------------------------


class GlobalModel:
    """The global MDP of a small network, enumerated in float64.

    Global states and actions are indexed in C order (agent 0 the most significant digit); ``states``
    (S, K) and ``actions`` (A, K) list their local components. ``kernel`` is P(s' | s, a), (S, A, S).
    """

    def __init__(self, mdp: NetworkedMDP):
        k, ns, na = mdp.n_agents, mdp.n_states, mdp.n_actions
        n_s, n_a = ns**k, na**k
        if n_s * n_a * n_s > MAX_EXACT_ENTRIES:
            raise ConfigError(f"networked MDP with {k} agents: the exact global model has {n_s} states and {n_a} "
                              f"actions ({n_s * n_a * n_s:.2e} kernel entries, limit {MAX_EXACT_ENTRIES:.0e}); use "
                              "fewer agents for exact checks, or the sampler (algorithm.advantages: sampled)")
        self.mdp = mdp
        self.states = np.stack(np.unravel_index(np.arange(n_s), (ns,) * k), 1)
        self.actions = np.stack(np.unravel_index(np.arange(n_a), (na,) * k), 1)
        self.kernel = self._kernel()
        # r_k(s_k, a_k) for every global (s, a): (S, A, K)
        self.reward = mdp.reward[np.arange(k)[None, None, :], self.states[:, None, :], self.actions[None, :, :]]
        self.mu = np.prod(mdp.initial[self.states], axis=1)  # product start distribution over global states

    def _kernel(self) -> np.ndarray:
        mdp = self.mdp
        s, a = self.states, self.actions
        code = mdp.neighbour_code(s)  # (S, K)
        kernel = np.ones((len(s), len(a), len(s)))
        for agent in range(mdp.n_agents):
            pk = mdp.kernel[agent][s[:, agent][:, None], a[None, :, agent], code[:, agent][:, None]]  # (S, A, nS)
            kernel *= pk[:, :, s[:, agent]]
        return kernel

    def joint_policy(self, local_probs: np.ndarray) -> np.ndarray:
        """(S, A) pi(a | s) = prod_k pi_k(a_k | s) from per-agent probabilities ``local_probs`` (S, K, nA)."""
        k = self.mdp.n_agents
        return np.prod(local_probs[:, np.arange(k)[None, :], self.actions], axis=2)

    def evaluate(self, pi: np.ndarray) -> dict:
        """Exact per-agent values of the joint policy ``pi`` (S, A): V (S, K), Q (S, A, K), the discounted
        state-action visitation ``d`` (S, A) from nu = mu x uniform actions (Algorithm 2's start), and the
        global value V(mu) = mean_k E_mu V_k."""
        g = self.mdp.gamma
        v, q = exact_values(np, self.kernel, self.reward, g, pi)
        p_pi = np.einsum("sa,sat->st", pi, self.kernel)
        eye = np.eye(len(p_pi))
        nu = self.mu[:, None] * np.full(pi.shape[1], 1.0 / pi.shape[1])[None, :]
        after_first = np.einsum("sa,sat->t", nu, self.kernel)  # the state after nu's first step
        d_state = (1 - g) * np.linalg.solve((eye - g * p_pi).T, after_first)
        d = (1 - g) * nu + g * d_state[:, None] * pi
        return {"v": v, "q": q, "d": d, "value": float((self.mu @ v).mean())}

    def optimal_value(self, tol: float = 1e-12, max_iter: int = 100_000) -> float:
        """V*(mu) of the global reward (1/K) sum_k r_k by value iteration."""
        r = self.reward.mean(2)
        v = np.zeros(len(self.states))
        for _ in range(max_iter):
            v_new = (r + self.mdp.gamma * self.kernel @ v).max(1)
            if np.abs(v_new - v).max() < tol:
                v = v_new
                break
            v = v_new
        return float(self.mu @ v)


def _spread(x: np.ndarray, axes: tuple[int, ...]) -> float:
    """max over the kept axes of (max - min over ``axes``): the largest difference between entries that
    agree on every axis not in ``axes``."""
    return float((x.max(axis=axes) - x.min(axis=axes)).max()) if axes else 0.0


def measured_decay(model: GlobalModel, values: dict, radii) -> dict:
    """Definitions 4.4 and 4.5 measured: for each r, max_k max |Q_k(s,a) - Q_k(s~,a~)| over pairs equal on
    N^r_k (states and actions), and the same for V_k over states."""
    mdp = model.mdp
    k, ns, na = mdp.n_agents, mdp.n_states, mdp.n_actions
    q_diff, v_diff = [], []
    for r in radii:
        qd = vd = 0.0
        for agent in range(k):
            outside = tuple(int(j) for j in np.flatnonzero(mdp.graph.distances[agent] > r))
            q = values["q"][:, :, agent].reshape((ns,) * k + (na,) * k)  # one axis per agent's state, then action
            qd = max(qd, _spread(q, outside + tuple(k + j for j in outside)))
            vd = max(vd, _spread(values["v"][:, agent].reshape((ns,) * k), outside))
        q_diff.append(qd)
        v_diff.append(vd)
    return {"radius": list(radii), "q": q_diff, "v": v_diff}
