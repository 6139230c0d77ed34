"""AMPO (chapter 3, Algorithm 1) on gymnax environments, with PPO on the same loop: one jitted
training program, vmapped over seeds.

    train = make_train(AMPOConfig(env="CartPole-v1", mirror_map="l2"))
    curves = jax.jit(jax.vmap(train))(jax.random.split(jax.random.key(0), 16))   # 16 seeds at once

Each update t (the loop below reads top to bottom, in the style of PureJaxRL):

1. **Rollout** of ``num_envs`` environments for ``num_steps`` steps with the current policy
   ``pi^t = Proj(eta_{t-1} f^t)``: the actor network outputs ``f`` (one value per action), the Bregman
   projection of eq. (13) (``mpo.rl.projections.project``) turns ``x = eta f`` into ``pi`` and the
   state's ``lambda``, the action is drawn from ``log pi`` (exact zeros of l2 or Tsallis are -inf
   logits, never drawn). Each step stores ``f[a]`` and ``lambda``: eq. (14)'s target needs them.
2. **Advantages** by GAE (gamma, lambda), normalised per minibatch, standing in for Q (as the
   thesis's experiments and their public code do; a state-dependent shift of Q is absorbed by the
   projection's lambda).
3. **Regression** (Algorithm 1, Line 1) for ``update_epochs`` passes over ``num_minibatches``
   minibatches, on the taken action only::

       f_new[a]  ~  A + grad h(pi^t)[a] / eta_t  =  A + max(eta_{t-1} f^t[a] + lambda^t, phi^-1(0)) / eta_t

   (grad h(pi^t) = phi^-1(pi^t), ``projections.mirror_coordinates``; for the negative entropy it is
   log pi^t and the update is Q-NPG), plus the critic's clipped value loss; Adam with gradient
   clipping, learning rate annealed linearly. ``target: eq14`` drops lambda^t as eq. (14) does, which
   changes nothing when the regression is exact but lets f add up every update's advantages; fitted on
   the taken actions only, that run declines late (docs/rl.md, "AMPO's late decline").
4. The next rollout uses ``eta_t = eta * eta_growth^t``: constant step sizes (``eta_growth`` 1) or
   geometrically growing ones (Theorem 4.3's linear rate needs ``eta_growth`` >= nu / (nu - 1)).

``loss: ppo`` replaces step 3 by PPO's clipped surrogate with an entropy bonus on the softmax policy
(the negative-entropy projection at eta = 1), everything else equal: the baseline of Figure 1.

Episodes follow gymnax's five-value step (``LegacyStepAPIWrapper``): a time limit ends the bootstrap
like a termination, as in the thesis's experiments (CartPole's 500-step cap), so returns are comparable
to its Figure 1. ``episode_return`` per update is the mean return of the episodes that ended during it
(NaN if none did).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, Literal, NamedTuple

from ..errors import ConfigError, check_positive


@dataclass(frozen=True)
class AMPOConfig:
    env: str = "CartPole-v1"
    loss: Literal["ampo", "ppo"] = "ampo"
    mirror_map: Any = "negentropy"       # an omega-potential: a name, {name: tsallis, q: 1.5} or {file: map.json} (ampo only)
    eta: float = 1.0                     # the actor's step size eta_0
    eta_growth: float = 1.0              # eta_t = eta * eta_growth^t (1: constant)
    total_timesteps: int = 500_000
    num_envs: int = 10
    num_steps: int = 128
    update_epochs: int = 10
    num_minibatches: int = 4
    learning_rate: float = 1e-3
    anneal_lr: bool = True
    max_grad_norm: float = 0.5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    vf_coef: float = 0.5
    clip_eps: float = 0.2                # the critic's value clipping; PPO's ratio clipping too
    ent_coef: float = 0.01               # ppo only
    hidden: int = 64
    projection_iters: int | None = None  # bisection halvings for maps without an exact projection
    # Divide the projected policy by its sum, as the thesis's public code does after its 10 halvings
    # (a bisection stopped early leaves |sum pi - 1| of the bracket's width); ours stops at float precision.
    projection_renormalize: bool = False
    target: Literal["grad_h", "eq14"] = "grad_h"  # Algorithm 1's grad h(pi^t) (lambda^t in), or eq. (14)'s (left out)
    normalize_advantages: bool = True    # per minibatch, as the thesis's public code does

    def __post_init__(self):
        check_positive(self, integers=("total_timesteps", "num_envs", "num_steps", "update_epochs", "num_minibatches",
                                       "hidden"), numbers=("eta", "eta_growth", "learning_rate", "max_grad_norm"))
        if self.num_updates < 1:
            raise ConfigError(f"total_timesteps ({self.total_timesteps}) is below one update of num_envs x num_steps "
                              f"= {self.num_envs * self.num_steps} steps")
        if (self.num_envs * self.num_steps) % self.num_minibatches:
            raise ConfigError(f"num_minibatches ({self.num_minibatches}) must divide num_envs x num_steps "
                              f"({self.num_envs * self.num_steps})")
        for k in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, k) <= 1.0:
                raise ConfigError(f"{k}: expected a number in [0, 1], got {getattr(self, k)!r}")
        for k in ("anneal_lr", "normalize_advantages", "projection_renormalize"):
            if not isinstance(getattr(self, k), bool):  # a string such as "no" would be truthy
                raise ConfigError(f"{k}: expected true or false, got {getattr(self, k)!r}")
        if self.target not in ("eq14", "grad_h"):
            raise ConfigError(f"target: expected eq14 (eq. (14) as written) or grad_h (Algorithm 1, Line 1: "
                              f"grad h(pi^t), lambda^t included), got {self.target!r}")
        pot = self.potential()  # an unknown map or a bad parameter fails here
        if self.loss == "ppo" and pot.name != "log":
            raise ConfigError("loss: ppo trains the softmax policy; leave mirror_map: negentropy (the softmax's map)")

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // (self.num_envs * self.num_steps)

    def potential(self):
        from .projections import as_potential

        return as_potential(dict(self.mirror_map) if isinstance(self.mirror_map, dict) else self.mirror_map)

    def replace(self, **changes) -> "AMPOConfig":
        return dataclasses.replace(self, **changes)


def regression_target(q, f_taken, lam, eta_prev, eta, phi_inv_zero, form: str = "grad_h"):
    """The regression target for f^{t+1}(s, a), in one of two forms that give the same policies when
    the regression is exact:

    - ``grad_h`` (the default): Q + max(eta_{t-1} f^t(s, a) + lambda^t_s, phi^-1(0)) / eta_t
      = Q + grad h(pi^t)(a) / eta_t, Algorithm 1's Line 1 (and the thesis's public code). For the
      negative entropy it is Q + log pi^t(a) / eta_t (Q-NPG, Example 3.7): f stays at the scale of
      log-probabilities.
    - ``eq14``: Q + max(eta_{t-1} f^t(s, a), phi^-1(0) - lambda^t_s) / eta_t, eq. (14) as written, the
      state's shift lambda^t_s left out because the next projection absorbs it. For the negative
      entropy it is Q + (eta_{t-1} / eta_t) f^t: f adds up every update's Q, which a network fitted on
      the taken actions only does not follow exactly (the late decline of docs/rl.md).

    Both give projected Q-descent for l2 (Example 3.6)."""
    from ..numerics import namespace

    xp = namespace(q)
    if form == "grad_h":
        return q + xp.maximum(eta_prev * f_taken + lam, phi_inv_zero) / eta
    return q + xp.maximum(eta_prev * f_taken, phi_inv_zero - lam) / eta


class Transition(NamedTuple):
    obs: Any
    action: Any
    reward: Any
    done: Any
    value: Any
    log_pi: Any     # log pi^t(a): PPO's ratio
    f_taken: Any    # f^t(a): eq. (14)'s target
    lam: Any        # lambda^t of the state: eq. (14)'s target
    returned: Any   # an episode ended here (LogWrapper)
    episode_return: Any
    entropy: Any    # of pi^t at the state (a diagnostic: how close to deterministic)


def projected_policy(x, pot, n_iter: int | None = None, renormalize: bool = False):
    """eq. (13)'s Bregman projection of the mirror coordinates ``x = eta f``: (log pi, lambda). With
    ``renormalize`` the policy is divided by its sum afterwards, as the thesis's public code does after
    its 10 halvings; lambda is the projection's either way."""
    import jax

    from .projections import project

    proj = project(x, pot, n_iter=n_iter)
    if renormalize:
        return proj.log_pi - jax.nn.logsumexp(proj.log_pi, axis=-1, keepdims=True), proj.lam
    return proj.log_pi, proj.lam


def make_env(name: str):
    """A gymnax environment with episode logging and the five-value step (see the module docstring)."""
    try:
        import gymnax
        from gymnax.wrappers import LegacyStepAPIWrapper, LogWrapper
    except ImportError as e:
        raise ConfigError(f"AMPO needs gymnax ({e}); install the pinned environment (requirements/lock.txt: "
                          f"gymnax==1.0.1)") from None
    why = env_problem(name)
    if why:
        raise ConfigError(f"env: {why}")
    env, params = gymnax.make(name)
    return LegacyStepAPIWrapper(LogWrapper(env)), params


def env_problem(name: str) -> str | None:
    """Why ``name`` is not a gymnax environment id (naming the nearest), or None; None without gymnax too
    (``make_env`` then says what to install)."""
    try:
        import gymnax
    except ImportError:
        return None
    known = list(gymnax.registered_envs)
    if name in known:
        return None
    from ..errors import nearest

    return (f"{name!r} is not a gymnax environment.{nearest(name, known)} Classic control: CartPole-v1, "
            f"Acrobot-v1; MinAtar: Breakout-MinAtar, ...")


def networks(n_actions: int, hidden: int, obs_rank: int):
    """Actor (f: one value per action) and critic, tanh MLPs with orthogonal initialisation, on the
    observation flattened (``obs_rank`` trailing axes: 1 for classic control, 3 for MinAtar)."""
    import flax.linen as nn
    import jax.numpy as jnp
    import numpy as np

    def dense(n, scale):
        return nn.Dense(n, kernel_init=nn.initializers.orthogonal(scale), bias_init=nn.initializers.constant(0.0))

    class ActorCritic(nn.Module):
        @nn.compact
        def __call__(self, obs):
            x = obs.reshape(obs.shape[:obs.ndim - obs_rank] + (-1,))
            a = nn.tanh(dense(hidden, np.sqrt(2))(x))
            a = nn.tanh(dense(hidden, np.sqrt(2))(a))
            f = dense(n_actions, 0.01)(a)
            c = nn.tanh(dense(hidden, np.sqrt(2))(x))
            c = nn.tanh(dense(hidden, np.sqrt(2))(c))
            return f, jnp.squeeze(dense(1, 1.0)(c), axis=-1)

    return ActorCritic()


def make_train(cfg: AMPOConfig, on_update: Callable[[Any], None] | None = None):
    """``train(key, psi=None) -> {"episode_return": (num_updates,), "eta": (num_updates,), ...}``, jit- and
    vmap-able; ``psi`` replaces a piecewise-linear map's widths (``mpo.rl.piecewise_map``), e.g. one
    member of a searched population per vmapped call. ``on_update(t)`` is called on the host after each
    update t (a progress bar): once per update, not once per seed, because t is not batched."""
    import jax
    import jax.numpy as jnp
    import optax

    from .piecewise_map import PiecewiseLinearPotential

    env, env_params = make_env(cfg.env)
    n_actions = env.action_space(env_params).n
    pot = cfg.potential()
    floor = pot.phi_inv_zero  # phi^-1(0): -inf for the negative entropy
    net = networks(n_actions, cfg.hidden, len(env.observation_space(env_params).shape))
    batch = cfg.num_envs * cfg.num_steps
    minibatch = batch // cfg.num_minibatches

    def policy(f, eta, pot):
        if cfg.loss == "ppo":
            logp = jax.nn.log_softmax(f)
            return logp, jnp.zeros(f.shape[:-1], f.dtype)
        return projected_policy(eta * f, pot, cfg.projection_iters, cfg.projection_renormalize)

    def schedule(count):
        frac = 1.0 - (count // (cfg.num_minibatches * cfg.update_epochs)) / cfg.num_updates
        return cfg.learning_rate * frac if cfg.anneal_lr else cfg.learning_rate

    tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(schedule, eps=1e-5))

    def train(key, psi=None):
        # A piecewise-linear map's widths may come in as an argument (traced: a member of a population).
        map_t = PiecewiseLinearPotential(jnp.asarray(pot.psi if psi is None else psi, jnp.float32)) \
            if isinstance(pot, PiecewiseLinearPotential) else pot
        key, k_net, k_env = jax.random.split(key, 3)
        obs0, _ = env.reset(k_env, env_params)
        params = net.init(k_net, obs0)
        opt_state = tx.init(params)
        obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_env, cfg.num_envs), env_params)

        def update(carry, t):
            params, opt_state, env_state, obs, key = carry
            eta_roll = cfg.eta * cfg.eta_growth ** t.astype(jnp.float32)  # pi^t = Proj(eta_{t-1} f^t)
            eta_next = eta_roll * cfg.eta_growth                             # pi^{t+1} = Proj(eta_t f^{t+1})

            # 1. rollout
            def step(c, _):
                env_state, obs, key = c
                key, k_act, k_step = jax.random.split(key, 3)
                f, value = net.apply(params, obs)
                log_pi, lam = policy(f, eta_roll, map_t)
                action = jax.random.categorical(k_act, log_pi)
                take = lambda v: jnp.take_along_axis(v, action[:, None], axis=-1)[:, 0]  # noqa: E731
                obs2, env_state, reward, done, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                    jax.random.split(k_step, cfg.num_envs), env_state, action, env_params)
                entropy = -jnp.where(log_pi > -jnp.inf, jnp.exp(log_pi) * log_pi, 0.0).sum(-1)
                tr = Transition(obs, action, reward, done, value, take(log_pi), take(f), lam,
                                info["returned_episode"], info["returned_episode_returns"], entropy)
                return (env_state, obs2, key), tr

            (env_state, obs, key), traj = jax.lax.scan(step, (env_state, obs, key), None, cfg.num_steps)

            # 2. advantages (GAE), the episode's end cutting the bootstrap
            _, last_value = net.apply(params, obs)

            def gae(c, tr):
                adv, next_value = c
                delta = tr.reward + cfg.gamma * next_value * (1 - tr.done) - tr.value
                adv = delta + cfg.gamma * cfg.gae_lambda * (1 - tr.done) * adv
                return (adv, tr.value), adv

            _, advantages = jax.lax.scan(gae, (jnp.zeros_like(last_value), last_value), traj, reverse=True)
            returns = advantages + traj.value

            # 3. regression (AMPO, eq. (14)) or PPO's surrogate, over epochs and minibatches
            def loss_fn(params, mb):
                tr, adv, ret = mb
                f, value = net.apply(params, tr.obs)
                v_clipped = tr.value + jnp.clip(value - tr.value, -cfg.clip_eps, cfg.clip_eps)
                value_loss = 0.5 * jnp.maximum((value - ret) ** 2, (v_clipped - ret) ** 2).mean()
                if cfg.normalize_advantages:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                if cfg.loss == "ppo":
                    logp = jax.nn.log_softmax(f)
                    logp_a = jnp.take_along_axis(logp, tr.action[:, None], axis=-1)[:, 0]
                    ratio = jnp.exp(logp_a - tr.log_pi)
                    surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv)
                    entropy = -(jnp.exp(logp) * logp).sum(-1).mean()
                    actor = -surrogate.mean() - cfg.ent_coef * entropy
                else:
                    f_a = jnp.take_along_axis(f, tr.action[:, None], axis=-1)[:, 0]
                    target = regression_target(adv, tr.f_taken, tr.lam, eta_roll, eta_next, floor, cfg.target)
                    actor = ((f_a - jax.lax.stop_gradient(target)) ** 2).mean()
                return actor + cfg.vf_coef * value_loss, (actor, value_loss)

            def epoch(c, _):
                params, opt_state, key = c
                key, k_perm = jax.random.split(key)
                perm = jax.random.permutation(k_perm, batch)
                flat = jax.tree.map(lambda x: x.reshape((batch,) + x.shape[2:]), (traj, advantages, returns))
                mbs = jax.tree.map(lambda x: x[perm].reshape((cfg.num_minibatches, minibatch) + x.shape[1:]), flat)

                def minibatch_step(c, mb):
                    params, opt_state = c
                    (_, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, mb)
                    updates, opt_state = tx.update(grads, opt_state, params)
                    return (optax.apply_updates(params, updates), opt_state), aux

                (params, opt_state), aux = jax.lax.scan(minibatch_step, (params, opt_state), mbs)
                return (params, opt_state, key), aux

            (params, opt_state, key), (actor_loss, value_loss) = jax.lax.scan(
                epoch, (params, opt_state, key), None, cfg.update_epochs)

            ended = traj.returned.sum()
            metrics = {"episode_return": jnp.where(ended > 0, (traj.episode_return * traj.returned).sum()
                                                   / jnp.maximum(ended, 1), jnp.nan),
                       "episodes": ended, "eta": eta_roll, "actor_loss": actor_loss.mean(),
                       "value_loss": value_loss.mean(),
                       "taken_probability": jnp.exp(traj.log_pi).mean(),
                       # diagnostics of a decline: the actor's output scale and the policy's entropy
                       "f_taken_abs": jnp.abs(traj.f_taken).mean(), "entropy": traj.entropy.mean(),
                       # the thesis's public code's curve: the last finished episode's return of every
                       # environment at every step, averaged (longer episodes weigh more)
                       "logged_return": traj.episode_return.mean()}
            if on_update is not None:
                jax.debug.callback(on_update, t)
            return (params, opt_state, env_state, obs, key), metrics

        carry = (params, opt_state, env_state, obs, key)
        _, metrics = jax.lax.scan(update, carry, jnp.arange(cfg.num_updates))
        return metrics

    return train


def run_seeds(cfg: AMPOConfig, seeds: int, seed: int = 0, on_update: Callable[[Any], None] | None = None) -> dict:
    """``seeds`` independent runs at once (one compiled program, vmapped); NumPy arrays (seeds, updates)."""
    import jax
    import numpy as np

    keys = jax.random.split(jax.random.key(seed), seeds)
    out = jax.jit(jax.vmap(make_train(cfg, on_update)))(keys)
    return {k: np.asarray(v) for k, v in out.items()}


def final_returns(curves, last: float = 0.1):
    """Per seed, the mean episode return over the last ``last`` fraction of updates (NaN-aware)."""
    import numpy as np

    r = np.asarray(curves["episode_return"])
    k = max(1, int(math.ceil(last * r.shape[-1])))
    return np.nanmean(r[..., -k:], axis=-1)


def final_return(curves, last: float = 0.1) -> float:
    """``final_returns`` averaged over the seeds."""
    import numpy as np

    return float(np.nanmean(final_returns(curves, last)))


__all__ = ["AMPOConfig", "make_train", "run_seeds", "final_return", "final_returns", "make_env", "env_problem"]
