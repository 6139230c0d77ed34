"""Policy mirror descent as chapter 4 runs it on Grid-World (section 4.1, L10598-10630; Table 2): a softmax
policy over one-hot states trained by SGD on the PMD objective, with Q estimated by GAE from sampled
episodes, and the mirror map given by phi^-1 (a named one, or the thesis's learned 126-unit network).

Each iteration t (one ``lax.scan`` step, read top to bottom):

1. **Rollout** of ``num_envs`` copies of the tabular MDP for ``num_steps`` steps with pi^t = softmax(theta^t):
   s' ~ P[s, a], reward r[s, a]; the infinite-horizon model has no episode end (a "termination" is
   already a reset inside P, ``gridworld.tabular_model``), so GAE bootstraps through every step.
2. **GAE** (gamma, lambda) with a tabular critic V_hat, giving A_hat at the visited (s, a) and the critic's
   targets A_hat + V_hat(s); the critic then moves to the mean target of each visited state (the exact
   least-squares fit of a table; an SGD critic at the policy's learning rate diverges on the states
   an agent visits most).
3. **SGD** for ``epochs`` passes over ``minibatches`` minibatches on the PMD objective (5) (L10406) for
   the sampled states, the expectation over actions by importance weighting the sampled action,

       loss(theta) = -eta pi_theta(a|s) / pi^t(a|s) A_hat(s, a) + D_h(pi_theta(.|s), pi^t(.|s)),

   with the Bregman term through its gradient only: grad_p D_h(p, q) = phi^-1(p) - phi^-1(q), so the
   surrogate <stopgrad(phi^-1(pi_theta)) - phi^-1(pi^t), pi_theta> has D_h's gradient for any map and
   never needs h = int phi^-1 (which a learned phi^-1 does not have in closed form). Plain SGD at
   Table 2's learning rate 40 on the logits (with the critic fitted exactly; see step 2).
4. **Theorem 2.2's quantities** per iteration (L10323-10340), from the exact model: the value mu . V^t,
   max ||Qhat_s - Q_s||_inf over the visited pairs (Qhat = A_hat + V_hat(s), averaged per pair; the
   thesis does not say how it treats unvisited pairs: here they are left out) and max_s ||pi^{t+1}_s - pi^t_s||_1.

``phi_inv`` is any ``(p, log_p) -> phi^-1(p)``, elementwise, increasing: ``named_phi_inv("l2")``, or
``learned_phi_inv(psi)`` for the thesis's network (L10478-10482): 126 hidden units with non-negative
kernels, activations split equally over x^3, (x)+^2, (x)+^1/2, (x)+^1/3, log((x)+ + 1e-3) and e^x, plus
a p + b log p with a, b >= 0, so the negative entropy (b = 1) and l2 (a = 1) are in the class. Its
parameters are traced, so a whole population is one vmapped program.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ConfigError, check_positive
from .pmd_jax import evaluate, stack_mdps
from .tabular import TabularMDP

ACTIVATIONS = ("cube", "square", "sqrt", "cbrt", "log", "exp")  # L10478-10482, in this order
HIDDEN = 126  # the thesis's hidden units: 21 per activation
LEARNING_RATE = 40.0  # Table 2
INITS = ("negentropy", "l2")


@dataclass(frozen=True)
class SGDPMDConfig:
    """Table 2's Grid-World column by default (2^18 = 128 x 64 x 32 environment steps)."""

    iterations: int = 128
    num_envs: int = 64
    num_steps: int = 32
    epochs: int = 32
    minibatches: int = 1
    learning_rate: float = LEARNING_RATE  # SGD on the policy's logits
    eta: float = 0.1
    gae_lambda: float = 0.95  # not given in the thesis

    def __post_init__(self):
        check_positive(self, integers=("iterations", "num_envs", "num_steps", "epochs", "minibatches"),
                       numbers=("learning_rate", "eta"))
        if (self.num_envs * self.num_steps) % self.minibatches:
            raise ConfigError(f"minibatches ({self.minibatches}) must divide num_envs x num_steps "
                              f"({self.num_envs * self.num_steps})")
        if not (isinstance(self.gae_lambda, (int, float)) and 0.0 <= self.gae_lambda <= 1.0):
            raise ConfigError(f"gae_lambda: expected a number in [0, 1], got {self.gae_lambda!r}")

    def replace(self, **changes) -> "SGDPMDConfig":
        return dataclasses.replace(self, **changes)


class SGDPMDRun(NamedTuple):
    value: jnp.ndarray  # (T + 1,) mu . V^t, t = 0 .. T (the last is the final policy's)
    q_error: jnp.ndarray  # (T,) max over visited pairs of |Qhat - Q|
    policy_step: jnp.ndarray  # (T,) max_s ||pi^{t+1}_s - pi^t_s||_1


# --------------------------------------------------------------------------------------------------
# phi^-1: named maps and the thesis's network
# --------------------------------------------------------------------------------------------------

def named_phi_inv(name) -> Callable:
    """phi^-1 of an omega-potential of ``mpo.rl.projections``: the objective library's u (``mpo.mirror_maps``)
    at (log p, log(1 - p)), which stays finite where a softmax probability underflows to 0 (the log
    probability does not)."""
    from ..mirror_maps import MAPS
    from ..numerics import namespace
    from .projections import as_potential

    pot = as_potential(name)
    u = MAPS[pot.name].u
    return lambda p, log_p: u(namespace(p), log_p, jnp.log1p(-p), **pot.params)


def n_params(hidden: int = HIDDEN) -> int:
    """(a, b) then the kernels w, biases beta and output weights c of ``hidden`` units."""
    if hidden % len(ACTIVATIONS):
        raise ConfigError(f"hidden: a multiple of {len(ACTIVATIONS)} (the activations split equally), got {hidden}")
    return 2 + 3 * hidden


def _act(kind: str, x):
    pos = jnp.maximum(x, 0.0)
    return {"cube": lambda: x**3, "square": lambda: pos**2, "sqrt": lambda: jnp.sqrt(pos),
            "cbrt": lambda: jnp.cbrt(pos), "log": lambda: jnp.log(pos + 1e-3), "exp": lambda: jnp.exp(x)}[kind]()


def learned_phi_inv(psi) -> Callable:
    """The thesis's phi^-1_psi(p) = a p + b log p + sum_k c_k s_k(w_k p + beta_k): a, b, w, c >= 0 through
    max(raw, 0) (non-negative kernels; an exact zero at the start, as ``mpo.learned``), so it is
    non-decreasing, and strictly increasing wherever a or b is positive."""
    h = (psi.shape[-1] - 2) // 3
    a, b = jnp.maximum(psi[0], 0.0), jnp.maximum(psi[1], 0.0)
    w, beta, c = jnp.maximum(psi[2:2 + h], 0.0), psi[2 + h:2 + 2 * h], jnp.maximum(psi[2 + 2 * h:], 0.0)
    per = h // len(ACTIVATIONS)

    def phi_inv(p, log_p):
        out = a * p + b * log_p
        for i, kind in enumerate(ACTIVATIONS):
            sl = slice(i * per, (i + 1) * per)
            out = out + _act(kind, p[..., None] * w[sl] + beta[sl]) @ c[sl]
        return out

    return phi_inv


P_MIN = 1e-3  # where a map's rise is measured from


def _rise(psi, p_min: float = P_MIN):
    p = jnp.asarray([p_min, 1.0], psi.dtype)
    v = learned_phi_inv(psi)(p, jnp.log(p))
    return v[1] - v[0]


def rise(psi, p_min: float = P_MIN) -> float:
    """phi^-1(1) - phi^-1(p_min) of the learned map: how far its mirror coordinates spread over the
    probabilities (negative entropy: 6.91, l2: 0.999). 0 means a constant phi^-1 on [p_min, 1], whose
    Bregman divergence is 0 there: PMD then ascends the surrogate alone, with no proximal term, and the
    "map" is a step size (the network's biases are free, so every unit can sit outside [0, 1])."""
    with jax.enable_x64(True):
        return float(_rise(jnp.asarray(psi, jnp.float64), p_min))


def scaled_to_rise(psi, target: float):
    """``psi`` with phi^-1 multiplied by target / rise(psi), so that the map keeps its shape and rises by
    ``target`` from p = 0.001 to 1 (a, b and the output weights c times one positive factor: phi^-1 is
    linear in them). jit- and vmap-able.

    Why: D_h scales with phi^-1, so phi^-1's scale acts as a step size, and with a free scale a search
    can shrink the proximal term away (a constant phi^-1: docs/rl.md). At a fixed rise it learns the
    map's shape alone, and the step size stays ``eta``'s. A map constant on [0.001, 1] has no shape to
    keep: all NaN, which a search ranks last."""
    psi = jnp.asarray(psi)
    spread = _rise(psi)
    factor = target / jnp.where(spread > 0, spread, 1.0)
    h = (psi.shape[-1] - 2) // 3
    ones = jnp.ones(2 * h, psi.dtype)
    scaled = psi * jnp.concatenate([jnp.full(2, factor, psi.dtype), ones, jnp.full(h, factor, psi.dtype)])
    return jnp.where(spread > 1e-9 * target, scaled, jnp.nan)


def psi0(kind: str = "negentropy", hidden: int = HIDDEN) -> np.ndarray:
    """The search's start: the negative entropy (b = 1) or l2 (a = 1), every hidden unit off (c = 0) with
    w = 1 and biases spread over [-1, 1]."""
    if kind not in INITS:
        raise ConfigError(f"init: expected one of {', '.join(INITS)}, got {kind!r}")
    out = np.zeros(n_params(hidden))
    out[0 if kind == "l2" else 1] = 1.0
    out[2:2 + hidden] = 1.0
    out[2 + hidden:2 + 2 * hidden] = np.tile(np.linspace(-1.0, 1.0, hidden // len(ACTIVATIONS)), len(ACTIVATIONS))
    return out


# --------------------------------------------------------------------------------------------------
# The training loop
# --------------------------------------------------------------------------------------------------

def pmd_sgd(P, r, mu, gamma, key, phi_inv: Callable, cfg: SGDPMDConfig) -> SGDPMDRun:
    """One run from the uniform policy (theta = 0) and a zero critic; jit- and vmap-able over MDPs, keys
    and phi^-1's parameters (close over them)."""
    S, A = r.shape
    n = cfg.num_envs * cfg.num_steps
    mb = n // cfg.minibatches
    theta0, v0 = jnp.zeros((S, A), r.dtype), jnp.zeros((S,), r.dtype)

    def loss_fn(theta, batch, log_pi_old):
        s, a, adv = batch
        log_pi = jax.nn.log_softmax(theta[s])  # (mb, A)
        pi = jnp.exp(log_pi)
        ratio = jnp.exp(jnp.take_along_axis(log_pi, a[:, None], axis=-1)[:, 0] - log_pi_old[s, a])
        old = jnp.exp(log_pi_old[s])
        grad_d = jax.lax.stop_gradient(phi_inv(pi, log_pi)) - phi_inv(old, log_pi_old[s])  # grad_p D_h(pi, pi^t)
        bregman = jnp.sum(grad_d * pi, axis=-1)
        return jnp.mean(-cfg.eta * ratio * adv + bregman)

    grad_fn = jax.grad(loss_fn)

    def iteration(carry, key):
        theta, v, s0 = carry
        k_roll, k_perm = jax.random.split(key)
        log_pi = jax.nn.log_softmax(theta)

        # 1. rollout, each environment going on from where the previous iteration left it
        def step(s, k):
            k_a, k_s = jax.random.split(k)
            a = jax.random.categorical(k_a, log_pi[s])
            s_next = jax.random.categorical(k_s, jnp.log(P[s, a]))
            return s_next, (s, a, r[s, a])

        s_last, (ss, aa, rr) = jax.lax.scan(step, s0, jax.random.split(k_roll, cfg.num_steps))

        # 2. GAE with the tabular critic, bootstrapping from the last state
        def gae(c, x):
            adv_next, v_next = c
            s, rew = x
            delta = rew + gamma * v_next - v[s]
            adv = delta + gamma * cfg.gae_lambda * adv_next
            return (adv, v[s]), adv

        _, adv = jax.lax.scan(gae, (jnp.zeros(cfg.num_envs, r.dtype), v[s_last]), (ss, rr), reverse=True)
        flat = (ss.reshape(-1), aa.reshape(-1), adv.reshape(-1))
        target = (adv + v[ss]).reshape(-1)
        visits = jnp.zeros(S, r.dtype).at[flat[0]].add(1.0)
        v_new = jnp.where(visits > 0, jnp.zeros(S, r.dtype).at[flat[0]].add(target) / jnp.maximum(visits, 1.0), v)

        # 4 (measured before the update). Theorem 2.2's estimation error at the visited pairs
        _, Q = evaluate(P, r, gamma, jnp.exp(log_pi))
        pair = flat[0] * A + flat[1]
        count = jnp.zeros(S * A, r.dtype).at[pair].add(1.0)
        q_hat = jnp.zeros(S * A, r.dtype).at[pair].add(target) / jnp.maximum(count, 1.0)
        q_error = jnp.max(jnp.where(count > 0, jnp.abs(q_hat - Q.reshape(-1)), 0.0))

        # 3. SGD on the PMD objective and the critic
        def epoch(theta, k):
            perm = jax.random.permutation(k, n)
            batches = jax.tree.map(lambda x: x[perm].reshape((cfg.minibatches, mb)), flat)

            def sgd_step(theta, batch):
                return theta - cfg.learning_rate * grad_fn(theta, batch, log_pi), None

            return jax.lax.scan(sgd_step, theta, batches)[0], None

        theta_new, _ = jax.lax.scan(epoch, theta, jax.random.split(k_perm, cfg.epochs))
        V, _ = evaluate(P, r, gamma, jnp.exp(log_pi))
        step_l1 = jnp.max(jnp.sum(jnp.abs(jax.nn.softmax(theta_new) - jnp.exp(log_pi)), axis=-1))
        return (theta_new, v_new, s_last), (mu @ V, q_error, step_l1)

    k_start, key = jax.random.split(key)
    s0 = jax.random.categorical(k_start, jnp.log(mu), shape=(cfg.num_envs,))  # start states drawn from mu
    (theta, _, _), (values, q_err, steps) = jax.lax.scan(iteration, (theta0, v0, s0),
                                                         jax.random.split(key, cfg.iterations))
    V_final, _ = evaluate(P, r, gamma, jax.nn.softmax(theta))
    return SGDPMDRun(jnp.concatenate([values, (mu @ V_final)[None]]), q_err, steps)


def _f64(a):
    return jnp.asarray(a, dtype=jnp.float64)


def run_batch(mdps: Sequence[TabularMDP], phi_inv_of, params, cfg: SGDPMDConfig, seed: int = 0) -> SGDPMDRun:
    """``pmd_sgd`` on each MDP (one size) with its own key (``split(key(seed), len(mdps))``), float64;
    ``phi_inv_of(params)`` builds phi^-1 (``params`` None for a named map's ``lambda _: named_phi_inv(...)``)."""
    P, r, mu, gamma = stack_mdps(mdps)
    with jax.enable_x64(True):
        keys = jax.random.split(jax.random.key(seed), len(mdps))
        p = None if params is None else _f64(params)

        def one(P, r, mu, gamma, key, p):
            return pmd_sgd(P, r, mu, gamma, key, phi_inv_of(p), cfg)

        out = jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, 0, None)))(_f64(P), _f64(r), _f64(mu), _f64(gamma), keys, p)
        return SGDPMDRun(*(np.asarray(x) for x in out))


def fitness_fn(mdps: Sequence[TabularMDP], cfg: SGDPMDConfig, *, objective: str = "final",
               rise_to: float | None = None):
    """An ``mpo.es.search`` fitness over the learned phi^-1's parameters: member i trains on the MDP its
    key draws, with that key's samples (antithetic partners share both); the final or the mean value.
    ``rise_to``: each member's map is first ``scaled_to_rise`` (the search then learns shapes only)."""
    if objective not in ("final", "mean"):
        raise ConfigError(f"objective: expected final or mean, got {objective!r}")
    P, r, mu, gamma = stack_mdps(mdps)

    def one(psi, key, P, r, mu, gamma):
        if rise_to is not None:
            psi = scaled_to_rise(psi, rise_to)
        k_mdp, k_run = jax.random.split(key)
        i = jax.random.randint(k_mdp, (), 0, len(mdps))
        v = pmd_sgd(P[i], r[i], mu[i], gamma[i], k_run, learned_phi_inv(psi), cfg).value
        return v[-1] if objective == "final" else jnp.mean(v)

    batched = jax.jit(jax.vmap(one, in_axes=(0, 0, None, None, None, None)))

    def fitness(population, keys, generation=0):  # generation: unused (the keys carry the randomness)
        with jax.enable_x64(True):
            return np.asarray(batched(_f64(population), keys, _f64(P), _f64(r), _f64(mu), _f64(gamma)))

    return fitness


FORMAT = "mpo.rl.learned_phi_inv/1"


def save_psi(path, psi, **provenance):
    """The learned phi^-1 network's parameters as a map file (``mpo.rl.map_files``)."""
    from .map_files import write

    return write(path, FORMAT, "psi", psi, hidden=(np.asarray(psi).size - 2) // 3, **provenance)


def load_psi(path) -> np.ndarray:
    from .map_files import read

    return read(path, FORMAT, "psi", lambda v: None if v.size > 2 and (v.size - 2) % (3 * len(ACTIVATIONS)) == 0
                else f"expected 2 + 3 x hidden numbers (hidden a multiple of {len(ACTIVATIONS)}), got {v.size}",
                "`mpo rl` with method pmd_search and estimator gae: <run folder>/search/map.json")
