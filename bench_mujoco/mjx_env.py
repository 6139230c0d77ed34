"""Engine ``mjx``: the bench's tasks as brax environments on the MJX backend (jit- and vmap-able).

``make_env(task)`` gives a subclass of brax's own ``Ant`` or ``Hopper`` whose system is built from the
task's ``mj_model()`` (so both engines step the very same model) and whose reset, observation, reward
and termination call the task's shared definitions (``bench_mujoco.tasks``) with ``jax.numpy``. With
``leg_penalty=0`` it reproduces brax's stock environment step for step (``tests/test_bench_parity.py``).
brax's PPO (``brax.training.agents.ppo.train``) trains on it directly.

``rollout(...)`` runs a batch of episodes of a policy under ``jax.lax.scan`` and returns per-step
rewards, dones and (optionally) observations and actions, for evaluation and parity checks.
"""

from __future__ import annotations

import logging
from typing import Callable

from .tasks import AntTask, HopperTask, Task, get_task

log = logging.getLogger("bench_mujoco.mjx_env")


def _env_classes():
    import jax

    from . import import_brax

    import_brax()
    from brax.envs.ant import Ant
    from brax.envs.base import State
    from brax.envs.hopper import Hopper
    from brax.io import mjcf
    from jax import numpy as jp

    class _TaskMixin:
        """Overrides brax's reset/step with the task's shared definitions."""

        def _install(self, task: Task):
            self.task = task
            # The system from the task's model (brax's loader + the MJX options): one model, two engines.
            self.sys = mjcf.load_model(task.mj_model())
            self._n_frames = task.frame_skip

        def reset(self, rng: jax.Array) -> State:
            task = self.task
            rng, rng1, rng2 = jax.random.split(rng, 3)
            u = jax.random.uniform(rng1, (self.sys.q_size(),), minval=-1.0, maxval=1.0)
            if task.reset_qvel_noise == "normal":
                z = jax.random.normal(rng2, (self.sys.qd_size(),))
            else:
                z = jax.random.uniform(rng2, (self.sys.qd_size(),), minval=-1.0, maxval=1.0)
            q, qd = task.reset_state(jp, u, z)
            return self.reset_to(q, qd)

        def reset_to(self, q: jax.Array, qd: jax.Array) -> State:
            """A state at the given qpos and qvel (warm start zero, as after brax's reset)."""
            ps = self.pipeline_init(q, qd)
            obs = self.task.observation(jp, ps.q, ps.qd, ps.x.pos[0])
            zero = jp.zeros(())
            metrics = {k: zero for k in self._metric_keys()}
            return State(ps, obs, zero, zero, metrics)

        def _metric_keys(self):
            keys = ["forward", "ctrl_cost", "x_position"]
            return keys + (["leg_cost"] if isinstance(self.task, AntTask) else [])

        def step(self, state: State, action: jax.Array) -> State:
            ps0 = state.pipeline_state
            ps = self.pipeline_step(ps0, action)
            terms = self.task.step_terms(jp, ps0.x.pos[0], ps.x.pos[0], ps.q, ps.qd, action)
            obs = self.task.observation(jp, ps.q, ps.qd, ps.x.pos[0])
            metrics = dict(state.metrics)
            metrics.update({k: terms[k] for k in self._metric_keys() if k in terms})
            metrics["x_position"] = ps.x.pos[0, 0]
            return state.replace(pipeline_state=ps, obs=obs, reward=terms["reward"], done=terms["done"],
                                 metrics=metrics)

    class MjxAnt(_TaskMixin, Ant):
        """brax's Ant (backend 'mjx') with the task's reward: ``ant`` or the Three-Legged Ant."""

        def __init__(self, task: AntTask):
            Ant.__init__(self, backend="mjx", ctrl_cost_weight=task.ctrl_cost_weight,
                         healthy_reward=task.healthy_reward, healthy_z_range=task.healthy_z_range,
                         reset_noise_scale=task.reset_noise_scale)
            self._install(task)

    class MjxHopper(_TaskMixin, Hopper):
        """brax's Hopper (backend 'mjx') with the task's (identical) definitions."""

        def __init__(self, task: HopperTask):
            Hopper.__init__(self, backend="mjx", forward_reward_weight=task.forward_reward_weight,
                            ctrl_cost_weight=task.ctrl_cost_weight, healthy_reward=task.healthy_reward,
                            healthy_state_range=task.healthy_state_range, healthy_z_range=task.healthy_z_range,
                            healthy_angle_range=task.healthy_angle_range,
                            reset_noise_scale=task.reset_noise_scale)
            self._install(task)

    return MjxAnt, MjxHopper


_CLASSES = None


def make_env(task: str | Task, **overrides):
    """The brax (MJX backend) environment of a task: ``make_env("tla", leg_penalty=2.0)``."""
    global _CLASSES
    task = get_task(task, **overrides)
    if _CLASSES is None:
        _CLASSES = _env_classes()
    MjxAnt, MjxHopper = _CLASSES
    return MjxAnt(task) if isinstance(task, AntTask) else MjxHopper(task)


_ROLLOUTS: dict = {}  # cache_key -> the jitted rollout program


def rollout(env, policy: Callable, key, n_episodes: int, episode_length: int | None = None,
            start=None, record: bool = False, deterministic: bool = True, policy_params=None, cache_key=None):
    """Run ``n_episodes`` episodes of ``policy(obs, key) -> action`` (batched over episodes).

    With ``policy_params`` the policy is ``policy(policy_params, obs, key)`` and the parameters are an
    argument of the compiled program, so with a ``cache_key`` (naming everything else the program
    depends on: task, policy, sizes) new parameters reuse it instead of compiling again (a search
    evaluates a new population every generation).

    ``start``: optional (qpos, qvel) arrays of shape (n_episodes, nq), (n_episodes, nv); else brax resets
    from ``key``. Returns a dict of numpy arrays: ``reward`` and ``alive`` (T, n) where ``alive`` is 1
    for steps taken before termination (the step on which an episode ends counts, as in brax's
    evaluator), ``return`` (n,), ``length`` (n,), and with ``record`` also ``obs`` (T+1, n, obs) and
    ``action`` (T, n, act). The episode ends at the first ``done``; later steps are masked.
    """
    import jax
    import numpy as np
    from jax import numpy as jp

    T = int(episode_length or env.task.episode_length)
    k_reset, k_act = jax.random.split(key)

    def run(params, k_reset, k_act, q0, qd0):
        if q0 is None:
            states = jax.vmap(env.reset)(jax.random.split(k_reset, n_episodes))
        else:
            states = jax.vmap(env.reset_to)(q0, qd0)

        def body(carry, k):
            st, alive = carry
            a = policy(st.obs, k) if params is None else policy(params, st.obs, k)
            nxt = jax.vmap(env.step)(st, a)
            r = nxt.reward * alive
            out = {"reward": r, "alive": alive}
            if record:
                out["obs"], out["action"] = st.obs, a
            alive = alive * (1.0 - nxt.done)
            return (nxt, alive), out

        (last, _), outs = jax.lax.scan(body, (states, jp.ones(n_episodes)), jax.random.split(k_act, T))
        if record:
            outs["final_obs"] = last.obs
        return outs

    q0, qd0 = (None, None) if start is None else (jp.asarray(start[0]), jp.asarray(start[1]))
    key_ = None if cache_key is None else (cache_key, n_episodes, T, record, start is None)
    fn = _ROLLOUTS.get(key_) if key_ is not None else None
    if fn is None:
        fn = jax.jit(run)
        if key_ is not None:
            if len(_ROLLOUTS) > 16:
                _ROLLOUTS.clear()
            _ROLLOUTS[key_] = fn
    outs = fn(policy_params, k_reset, k_act, q0, qd0)
    outs = jax.tree_util.tree_map(np.asarray, outs)
    res = {"reward": outs["reward"], "alive": outs["alive"], "return": outs["reward"].sum(0),
           "length": outs["alive"].sum(0)}
    if record:
        res["obs"] = np.concatenate([outs["obs"], outs["final_obs"][None]], 0)
        res["action"] = outs["action"]
    return res
