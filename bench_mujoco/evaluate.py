"""Returns of a policy on a task, on either engine: mean and standard error over episodes."""

from __future__ import annotations

import logging
import time
from typing import Mapping

import numpy as np

from mpo.statistics import mean_se

from .numpy_policies import NumpyPolicy
from .policy import PolicyConfig, act
from .tasks import Task, get_task

log = logging.getLogger("bench_mujoco.evaluate")


def summarise(returns, lengths, wall_s: float | None = None) -> dict:
    r = np.asarray(returns, dtype=np.float64)
    mean, se = mean_se(r)
    out = {"mean": mean, "se": se, "std": float(r.std(ddof=1)) if r.size > 1 else None, "n": int(r.size),
           "mean_length": float(np.mean(lengths))}
    if wall_s is not None:
        out["wall_s"] = round(wall_s, 2)
    return out


def jax_policy(params: Mapping[str, np.ndarray], config: PolicyConfig, deterministic: bool):
    """``policy(obs, key) -> action`` in JAX for the mjx engine (the same network as ``NumpyPolicy``)."""
    import jax
    import jax.numpy as jnp

    p = {k: jnp.asarray(v) for k, v in params.items()}

    def policy(obs, key):
        noise = None if deterministic else jax.random.normal(key, (*obs.shape[:-1], config.action_size))
        return act(jnp, p, obs, config, noise)[0]

    return policy


def evaluate(params, config: PolicyConfig, task: str | Task, engine: str = "mujoco", episodes: int = 100,
             seed: int = 0, deterministic: bool = False, episode_length: int | None = None,
             nthread: int | None = None) -> dict:
    """Mean +- standard error of the return of ``episodes`` episodes (starts drawn from ``seed``)."""
    task = get_task(task)
    t0 = time.time()
    if engine == "mujoco":
        from .native import NativeEngine, run_episodes

        with NativeEngine(task, nthread=nthread) as eng:
            res = run_episodes(eng, NumpyPolicy(params, config, deterministic, n_envs=episodes), episodes,
                               np.random.default_rng(seed), episode_length, show_progress=True)
    elif engine == "mjx":
        import jax

        from .mjx_env import make_env, rollout

        env = make_env(task)
        res = rollout(env, jax_policy(params, config, deterministic), jax.random.PRNGKey(seed), episodes,
                      episode_length)
    else:
        from mpo.errors import ConfigError, nearest

        raise ConfigError(f"unknown engine {engine!r}: choose mujoco or mjx.{nearest(engine, ['mujoco', 'mjx'])}")
    out = summarise(res["return"], res["length"], time.time() - t0)
    out.update(engine=engine, task=task.name, deterministic=deterministic, seed=seed,
               task_definition=task.to_dict())  # the penalty weight etc. the number was measured with
    return out


def evaluate_agents(params, config: PolicyConfig, task: str | Task, episodes: int = 100, seed: int = 0,
                    engine: str = "mujoco", deterministic: bool = False, episode_length: int | None = None,
                    nthread: int | None = None, show_progress: bool = False, common_noise: bool = False) -> dict:
    """Returns of many agents at once: ``params`` stacked (leading axis = agent), ``episodes`` each.

    Every agent meets the same ``episodes`` start states (drawn from ``seed``), so differences
    between agents are not differences of luck in the starts. With ``common_noise`` they also meet
    the same action noise in their j-th episode (a search's common random numbers), and an agent's
    returns are the same whatever other agents share the call. Returns ``return`` and ``length``
    arrays of shape (agents, episodes)."""
    from .native import start_states

    task = get_task(task)
    n_agents = next(iter(params.values())).shape[0]
    n = n_agents * episodes
    q0, qd0 = start_states(task, np.random.default_rng([seed, 7]), episodes)  # the same on both engines
    q, qd = np.tile(q0, (n_agents, 1)), np.tile(qd0, (n_agents, 1))
    if engine == "mujoco":
        from .native import NativeEngine, run_episodes
        from .numpy_policies import StackedPolicy

        with NativeEngine(task, nthread=nthread) as eng:
            pol = StackedPolicy(params, config, np.repeat(np.arange(n_agents), episodes), deterministic,
                                np.tile(np.arange(episodes), n_agents) if common_noise else None)
            res = run_episodes(eng, pol, n, np.random.default_rng([seed, 8]), episode_length, start=(q, qd),
                               show_progress=show_progress)
    elif engine == "mjx":
        import jax
        import jax.numpy as jnp

        from .mjx_env import make_env, rollout

        import json

        env = make_env(task)
        p = {k: jnp.asarray(v) for k, v in params.items()}
        start = (jnp.asarray(q, jnp.float32), jnp.asarray(qd, jnp.float32))

        def policy(p, obs, key):
            o = obs.reshape(n_agents, episodes, -1)
            if deterministic:
                noise = None
            elif common_noise:  # one draw per episode index, shared by the agents
                noise = jnp.broadcast_to(jax.random.normal(key, (episodes, config.action_size)),
                                         (n_agents, episodes, config.action_size))
            else:
                noise = jax.random.normal(key, (n_agents, episodes, config.action_size))
            a = jax.vmap(lambda pa, oa, na: act(jnp, pa, oa, config, na)[0], in_axes=(0, 0, None if noise is None else 0))(p, o, noise)
            return a.reshape(n, config.action_size)

        # the program depends on the task, the network and the sizes, not on the parameters: compiled once
        cache = ("evaluate_agents", json.dumps(task.to_dict(), sort_keys=True), config, deterministic, common_noise,
                 n_agents, episodes)
        res = rollout(env, policy, jax.random.PRNGKey(seed + 1), n, episode_length, start=start, policy_params=p,
                      cache_key=cache)
    else:
        from mpo.errors import ConfigError, nearest

        raise ConfigError(f"unknown engine {engine!r}: choose mujoco or mjx.{nearest(engine, ['mujoco', 'mjx'])}")
    return {"return": np.asarray(res["return"]).reshape(n_agents, episodes),
            "length": np.asarray(res["length"]).reshape(n_agents, episodes)}
