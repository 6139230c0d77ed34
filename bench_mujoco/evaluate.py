"""Returns of a policy on a task, on either engine: mean and standard error over episodes."""

from __future__ import annotations

import logging
import time
from typing import Mapping

import numpy as np

from .policy import NumpyPolicy, PolicyConfig, act
from .tasks import Task, get_task

log = logging.getLogger("bench_mujoco.evaluate")


def summarise(returns, lengths, wall_s: float | None = None) -> dict:
    r = np.asarray(returns, dtype=np.float64)
    n = r.size
    out = {"mean": float(r.mean()), "se": float(r.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan"),
           "std": float(r.std(ddof=1)) if n > 1 else float("nan"), "n": int(n),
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
            res = run_episodes(eng, NumpyPolicy(params, config, deterministic), episodes,
                               np.random.default_rng(seed), episode_length, progress=True)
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
    out.update(engine=engine, task=task.name, deterministic=deterministic, seed=seed)
    return out
