"""Engine ``mujoco``: native MuJoCo through ``mujoco.rollout``, many states at once, numpy throughout.

One env step of a batch of N environments is one ``Rollout.rollout`` call of ``frame_skip`` physics
steps from N states with each env's action held for the step (threads split the batch); the policy is
applied between calls. Observation, reward and termination are the task's shared definitions
(``bench_mujoco.tasks``) evaluated with numpy. This is the CPU default for datasets and evaluation:
float64 physics, no compilation, faster than brax-mjx on a CPU (docs/bench.md has the rates).

State carried per environment (``NativeState``), matching what brax's MJX env carries:
* qpos, qvel, time;
* the solver warm start (``qacc_warmstart``): MJX keeps it in its data between env steps, and with
  brax's Ant options (one Newton iteration) it changes the result. ``rollout`` does not return it, but
  with Euler integration ``qvel' = qvel + h * qacc`` exactly, so it is recovered from the last two
  substeps' velocities (exact when implicit damping is off, as in Ant; approximate for Hopper, whose
  solver runs to convergence so the warm start hardly matters);
* the torso position the task reads: MuJoCo's ``xpos`` after ``mj_step`` is the kinematics of the state
  before the last substep, and brax reads exactly that, so we keep ``torso_pos(qpos of substep
  frame_skip - 1)``.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from typing import Callable

import numpy as np

from .tasks import Task, get_task

log = logging.getLogger("bench_mujoco.native")


def start_states(task: Task, rng: np.random.Generator, n: int, nq: int | None = None, nv: int | None = None):
    """(qpos, qvel) of n draws from the task's reset distribution, in numpy: the same starts for
    either engine (the mjx engine takes them through ``reset_to``)."""
    if nq is None or nv is None:
        m = task.mj_model()
        nq, nv = m.nq, m.nv
    u = rng.uniform(-1.0, 1.0, (n, nq))
    z = rng.standard_normal((n, nv)) if task.reset_qvel_noise == "normal" else rng.uniform(-1, 1, (n, nv))
    return task.reset_state(np, u, z)


@dataclasses.dataclass
class NativeState:
    qpos: np.ndarray  # (n, nq)
    qvel: np.ndarray  # (n, nv)
    warm: np.ndarray  # (n, nv) qacc warm start for the next physics step
    x_torso: np.ndarray  # (n, 3) torso position as the task reads it
    time: np.ndarray  # (n,)

    def take(self, idx) -> "NativeState":
        return NativeState(self.qpos[idx], self.qvel[idx], self.warm[idx], self.x_torso[idx], self.time[idx])

    def __len__(self) -> int:
        return self.qpos.shape[0]


class NativeEngine:
    """Batched native stepping of one task. ``nthread`` defaults to the machine's cores."""

    def __init__(self, task: str | Task, nthread: int | None = None, **overrides):
        import mujoco
        from mujoco import rollout

        self.task = get_task(task, **overrides)
        self.model = self.task.mj_model()
        self.nq, self.nv, self.nu = self.model.nq, self.model.nv, self.model.nu
        self.nthread = int(nthread if nthread is not None else (os.cpu_count() or 1))
        self._datas = [mujoco.MjData(self.model) for _ in range(max(1, self.nthread))]
        self._pool = rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self.nstate = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
        self._q = slice(1, 1 + self.nq)  # FULLPHYSICS layout: time, qpos, qvel, act, ...
        self._v = slice(1 + self.nq, 1 + self.nq + self.nv)
        self._models: dict[int, list] = {}
        self._buffers: dict[int, tuple] = {}
        self.frame_skip = self.task.frame_skip
        self.timestep = float(self.model.opt.timestep)

    def close(self):
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- states ------------------------------------------------------------------------------------------

    def reset(self, rng: np.random.Generator, n: int) -> NativeState:
        """n states from the task's reset distribution (numpy's generator)."""
        return self.state_at(*start_states(self.task, rng, n, self.nq, self.nv))

    def state_at(self, qpos, qvel) -> NativeState:
        """States at given qpos/qvel (as after a reset: warm start zero, torso from qpos).

        Quaternions in qpos are normalised, as MJX's ``forward`` (brax's ``pipeline_init``) does: brax's
        first observation and the first step then start from the same numbers."""
        import mujoco

        qpos = np.array(qpos, dtype=np.float64, ndmin=2)
        for row in qpos:
            mujoco.mj_normalizeQuat(self.model, row)
        qvel = np.array(qvel, dtype=np.float64, ndmin=2)
        n = qpos.shape[0]
        x_torso = np.array(self.task.torso_pos(np, qpos), dtype=np.float64, copy=True)
        return NativeState(qpos, qvel, np.zeros((n, self.nv)), x_torso, np.zeros(n))

    def observe(self, s: NativeState) -> np.ndarray:
        return self.task.observation(np, s.qpos, s.qvel, s.x_torso)

    # -- stepping ----------------------------------------------------------------------------------------------

    def _bufs(self, n):
        if n not in self._buffers:
            self._buffers[n] = (np.empty((n, self.nstate)), np.empty((n, self.frame_skip, self.nu)),
                                np.empty((n, self.frame_skip, self.nstate)), np.empty((n, self.frame_skip, 0)))
            self._models[n] = [self.model] * n
            if len(self._buffers) > 8:  # batch sizes shrink as episodes end: keep a few
                k = next(iter(self._buffers))
                self._buffers.pop(k), self._models.pop(k)
        return self._buffers[n]

    def chunk_size(self, n: int) -> int:
        """Environments per thread-pool task: 4 tasks per thread (rollout's default, 10, costs more
        scheduling than it saves on calls of only frame_skip physics steps)."""
        return max(1, n // (4 * max(1, self.nthread)))

    def physics(self, s: NativeState, action: np.ndarray) -> tuple[NativeState, np.ndarray]:
        """One env step of physics: (next state, substep states (n, frame_skip, nstate))."""
        n = len(s)
        init, ctrl, out, sens = self._bufs(n)
        init[:, 0] = s.time
        init[:, self._q] = s.qpos
        init[:, self._v] = s.qvel
        if init.shape[1] > self._v.stop:
            init[:, self._v.stop:] = 0.0
        ctrl[:] = action[:, None, :]
        warm = np.ascontiguousarray(s.warm)
        self._pool.rollout(self._models[n], self._datas, init, ctrl, skip_checks=True, nstep=self.frame_skip,
                           initial_warmstart=warm, state=out, sensordata=sens, chunk_size=self.chunk_size(n))
        last = out[:, -1]
        q, qd = last[:, self._q].copy(), last[:, self._v].copy()
        if self.frame_skip > 1:
            q_prev, qd_prev = out[:, -2, self._q], out[:, -2, self._v]
        else:
            q_prev, qd_prev = s.qpos, s.qvel
        # copies: ``out`` is a buffer reused by the next call, and torso_pos may return a view
        x_torso = np.array(self.task.torso_pos(np, q_prev), dtype=np.float64, copy=True)
        nxt = NativeState(q, qd, (qd - qd_prev) / self.timestep, x_torso, last[:, 0].copy())
        return nxt, out

    def step(self, s: NativeState, action: np.ndarray):
        """(next state, observation, reward terms) of one env step; terms has reward and done."""
        action = np.asarray(action, dtype=np.float64)
        nxt, _ = self.physics(s, action)
        terms = self.task.step_terms(np, s.x_torso, nxt.x_torso, nxt.qpos, nxt.qvel, action)
        return nxt, self.observe(nxt), terms


def run_episodes(engine: NativeEngine, policy: Callable, n: int, rng: np.random.Generator,
                 episode_length: int | None = None, start=None, record: bool = False,
                 show_progress: bool = False) -> dict:
    """Run n episodes of ``policy(obs, rng) -> (action, raw_action)`` to termination or the horizon.

    A policy with ``indexed = True`` is called as ``policy(obs, rng, env_index)`` with the indices
    (into 0..n-1) of the environments still running (``StackedPolicy``: one agent per environment).

    Finished episodes leave the batch, so later calls step only the live ones. ``start``: optional
    (qpos, qvel) arrays. Returns ``return`` (n,), ``length`` (n,), ``reward`` (T, n) (zero after the
    end); with ``record`` also ``obs`` (T+1, n, obs), ``action`` and ``raw_action`` (T, n, act), and
    ``qpos``/``qvel`` of the start states.
    """
    T = int(episode_length or engine.task.episode_length)
    s = engine.reset(rng, n) if start is None else engine.state_at(*start)
    obs = engine.observe(s)
    rewards = np.zeros((T, n))
    length = np.zeros(n, dtype=np.int64)
    live = np.arange(n)
    rec = {}
    if record:
        rec = {"obs": np.zeros((T + 1, n, engine.task.obs_size)),
               "action": np.zeros((T, n, engine.task.action_size)),
               "raw_action": np.zeros((T, n, engine.task.action_size)),
               "qpos": s.qpos.copy(), "qvel": s.qvel.copy()}
        rec["obs"][0] = obs
    bar = None
    if show_progress:
        from tqdm import tqdm

        bar = tqdm(total=T, unit="step", desc=f"{engine.task.name} x{n}", mininterval=5)
    indexed = getattr(policy, "indexed", False)  # a policy of many agents needs to know which env is which
    for t in range(T):
        a, raw = policy(obs, rng, live) if indexed else policy(obs, rng)
        s, obs, terms = engine.step(s, a)
        rewards[t, live] = terms["reward"]
        length[live] += 1
        if record:
            rec["action"][t, live], rec["raw_action"][t, live] = a, raw
            rec["obs"][t + 1, live] = obs
        keep = terms["done"] < 0.5
        if not keep.all():
            live, s, obs = live[keep], s.take(keep), obs[keep]
        if bar is not None:
            bar.update(1)
        if live.size == 0:
            break
    if bar is not None:
        bar.close()
    return {"return": rewards.sum(0), "length": length, "reward": rewards, **rec}
