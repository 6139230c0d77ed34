"""The native engine's policies (``bench_mujoco.native.run_episodes`` calls them): one agent
(``NumpyPolicy``) or many in one batch of environments (``StackedPolicy``), both through
``exact_math.forward_reproducible``."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .exact_math import forward_reproducible
from .policy import PolicyConfig


class NumpyPolicy:
    """A policy evaluated in numpy, for the native engine: ``policy(obs, rng) -> (action, raw)``.

    The network runs through ``forward_reproducible`` (the same bits on every machine). ``indexed``: it
    is called with the live environments' indices and draws noise for all ``n_envs`` environments at
    every step, so an environment's noise does not depend on which others have ended (pass ``n_envs``;
    without it the noise is drawn for the rows given, as before)."""

    def __init__(self, params: Mapping[str, np.ndarray], config: PolicyConfig, deterministic: bool = False,
                 n_envs: int | None = None):
        self.params = {k: np.asarray(v, dtype=np.float64) for k, v in params.items()}
        self.config = config
        self.deterministic = deterministic
        self.n_envs = n_envs
        self.indexed = n_envs is not None

    def __call__(self, obs: np.ndarray, rng: np.random.Generator | None = None, env_index: np.ndarray | None = None):
        obs = np.asarray(obs, np.float64)
        flat = obs.reshape(-1, obs.shape[-1])
        noise = None
        if not self.deterministic:
            if self.n_envs is not None and env_index is not None:
                noise = rng.standard_normal((self.n_envs, self.config.action_size))[env_index]
            else:
                noise = rng.standard_normal((flat.shape[0], self.config.action_size))
        a, raw = forward_reproducible(self.params, flat, self.config, noise)
        shape = (*obs.shape[:-1], self.config.action_size)
        return a.reshape(shape), raw.reshape(shape)


class StackedPolicy:
    """Many agents in one batch of environments, in numpy: environment ``i`` is run by agent
    ``agent_of[i]``. ``params`` are stacked (leading axis = agent). Called by ``run_episodes`` with
    the indices of the live environments; each row goes through its agent's network
    (``forward_reproducible`` with per-row tensors: the same bits as that agent alone).

    ``noise_of`` (optional): environment -> row of the action noise. By default every environment
    has its own noise; with ``noise_of[i]`` = the episode index of environment ``i``, every agent
    meets the same noise in its j-th episode (common random numbers: what an ES compares), and an
    agent's returns do not depend on how many other agents share the batch."""

    indexed = True

    def __init__(self, params: Mapping[str, np.ndarray], config: PolicyConfig, agent_of: np.ndarray,
                 deterministic: bool = False, noise_of: np.ndarray | None = None):
        self.stacked = {k: np.asarray(v, dtype=np.float64) for k, v in params.items()}
        self.config = config
        self._cached_index, self._cached = None, {}
        self.agent_of = np.asarray(agent_of)
        self.deterministic = deterministic
        self.noise_of = None if noise_of is None else np.asarray(noise_of)

    def __call__(self, obs: np.ndarray, rng: np.random.Generator | None, env_index: np.ndarray):
        noise = None
        if not self.deterministic:
            # one draw for every environment (or noise row), live or not, so an agent's noise does not
            # depend on which other environments have ended
            if self.noise_of is None:
                noise = rng.standard_normal((self.agent_of.size, self.config.action_size))[env_index]
            else:
                rows = rng.standard_normal((int(self.noise_of.max()) + 1, self.config.action_size))
                noise = rows[self.noise_of[env_index]]
        return forward_reproducible(self._rows(env_index), obs, self.config, noise)

    def _rows(self, env_index: np.ndarray) -> dict[str, np.ndarray]:
        """Each live environment's agent's tensors (n, ...), kept until the set of live envs changes."""
        env_index = np.asarray(env_index)
        if self._cached_index is None or not np.array_equal(self._cached_index, env_index):
            who = self.agent_of[env_index]
            self._cached = {k: v[who] for k, v in self.stacked.items()}
            self._cached_index = env_index.copy()
        return self._cached
