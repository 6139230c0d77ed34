"""The bench's tasks, each defined once and used by both engines.

A task is the model (brax's own MJCF asset, loaded by brax's loader, with the solver options brax's MJX
environment uses), the reset distribution, the observation, the reward, the termination and the frame
skip. Every function here takes an array namespace ``xp`` (``numpy`` or ``jax.numpy``) and works on
batched arrays (leading axes are batch axes), so the native engine (numpy, ``mujoco.rollout``) and the
MJX engine (a brax ``PipelineEnv``) compute the same quantities from the same code.

What brax's environments compute, reproduced exactly (``tests/test_bench_parity.py`` checks our MJX
environment against brax's stock ``Ant``/``Hopper`` step for step):

* Positions in the reward and termination come from brax's ``pipeline_state.x.pos``, i.e. MuJoCo's
  ``xpos``. After ``mj_step`` that is the kinematics of the state *before the last physics substep*
  (MuJoCo computes kinematics, then integrates). So the torso position a task reads after an env step is
  ``torso_pos(qpos after frame_skip - 1 substeps)``, and after a reset it is ``torso_pos(qpos)``. The
  native engine carries that position in its state; ``torso_pos`` maps qpos to it without
  ``mj_kinematics`` (a test checks the map against MuJoCo).

Tasks
-----
``ant``
    brax's Ant (obs 27, action 8, 5 frames of 0.01 s): reward = forward velocity of the torso + 1
    (healthy) - 0.5 * sum(a^2); ends when torso z leaves [0.2, 1.0].
``tla``
    The Three-Legged Ant: ``ant`` minus ``leg_penalty * (a_hip^2 + a_ankle^2)`` of the fourth leg
    (actuators 0 and 1 in brax's ant.xml: ``hip_4`` and ``ankle_4``, the leg whose foot rests at
    (+0.4, -0.4), front right when the ant runs along +x). Why this cost, and why its default weight,
    is in ``AntTask``'s docstring and docs/bench.md.
``hopper``
    brax's Hopper (obs 11, action 3, 4 frames of 0.002 s): reward = forward velocity + 1 - 1e-3 * sum(a^2);
    ends when the torso is below 0.7, the torso angle leaves (-0.2, 0.2) or any of q[2:], qd leaves
    (-100, 100).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import logging
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from mpo.errors import ConfigError, nearest

log = logging.getLogger("bench_mujoco.tasks")

EPISODE_LENGTH = 1000  # brax's and the thesis's episode length (steps of frame_skip physics substeps)


def brax_asset(name: str) -> Path:
    """Path of one of brax's environment assets, found without importing brax."""
    spec = importlib.util.find_spec("brax")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError("the MuJoCo bench needs brax: pip install -e '.[jax]' (brax==0.14.2)")
    path = Path(list(spec.submodule_search_locations)[0]) / "envs" / "assets" / name
    if not path.is_file():
        raise ConfigError(f"brax's asset {path} is missing: reinstall brax==0.14.2")
    return path


@dataclasses.dataclass(frozen=True)
class Task:
    """Common part of a task. Subclasses define the physics-specific functions."""

    name: str
    asset: str  # brax asset file name
    frame_skip: int
    obs_size: int
    action_size: int
    # MuJoCo options applied to the model (the same values brax's env gives its MJX system)
    options: tuple = ()
    episode_length: int = EPISODE_LENGTH

    # -- model -------------------------------------------------------------------------------------

    def mj_model(self):
        """A fresh ``mujoco.MjModel`` of this task: brax's loader (it fuses joint-less bodies) + options."""
        import mujoco

        model = _load_brax_model(self.asset)
        model = _copy_model(model)
        for key, value in self.options:
            if key == "solver":
                model.opt.solver = int(getattr(mujoco.mjtSolver, value))
            elif key == "disableflags":
                model.opt.disableflags = int(model.opt.disableflags) | int(getattr(mujoco.mjtDisableBit, value))
            elif key == "iterations":
                model.opt.iterations = int(value)
            elif key == "ls_iterations":
                model.opt.ls_iterations = int(value)
            else:  # pragma: no cover - a programming error in a task definition
                raise ValueError(f"unknown option {key}")
        assert isinstance(model, mujoco.MjModel)
        return model

    @property
    def dt(self) -> float:
        return float(self.timestep * self.frame_skip)

    @property
    def timestep(self) -> float:
        return float(_load_brax_model(self.asset).opt.timestep)

    def init_qpos(self) -> np.ndarray:
        """brax's ``sys.init_q``: the MJCF's custom ``init_qpos`` if present, else ``qpos0``."""
        return _init_qpos(self.asset)

    def to_dict(self) -> dict:
        """JSON-safe: infinite bounds (Hopper's healthy z has no upper one) become "inf" / "-inf"."""
        d = {f.name: _json_safe(getattr(self, f.name)) for f in dataclasses.fields(self)}
        d["options"] = dict(self.options)
        return d

    # -- shared definitions (xp = numpy or jax.numpy) ------------------------------------------------

    def reset_state(self, xp, u_q, z_qd):
        """(qpos, qvel) from standard noise: ``u_q`` ~ U(-1, 1) of shape (..., nq), ``z_qd`` of (..., nv)
        (standard normal for Ant, U(-1, 1) for Hopper: ``reset_qvel_noise`` says which)."""
        q = xp.asarray(self.init_qpos()) + self.reset_noise_scale * u_q
        qd = self.reset_noise_scale * z_qd
        return q, qd

    def torso_pos(self, xp, q):  # pragma: no cover - abstract
        raise NotImplementedError

    def observation(self, xp, q, qd, x_torso):  # pragma: no cover - abstract
        raise NotImplementedError

    def step_terms(self, xp, x_prev, x_torso, q, qd, action) -> dict:  # pragma: no cover - abstract
        """Reward, done and the named reward terms of one env step (all shape (...,))."""
        raise NotImplementedError


_ANT_MJX_OPTIONS = (("solver", "mjSOL_NEWTON"), ("disableflags", "mjDSBL_EULERDAMP"), ("iterations", 1),
                    ("ls_iterations", 4))
# What brax's Ant sets for backend='mjx' (brax/envs/ant.py): Newton solver, no implicit damping in Euler,
# one solver iteration, four line-search iterations. A test checks these against brax's MJX system.


@dataclasses.dataclass(frozen=True)
class AntTask(Task):
    """brax's Ant, optionally with the Three-Legged-Ant penalty on the fourth leg.

    The penalty (the thesis leaves it open, "utilising the fourth leg results in significant
    penalties"): ``leg_penalty * sum(a[i]^2 for i in penalised_actuators)`` per step, on the actions of
    the fourth leg's two motors (``hip_4``, ``ankle_4``: actions 0 and 1 in brax's ant.xml).

    Why actuator effort and not foot contact:
    * "using" a leg is driving it; an unactuated leg still swings and may touch the floor, but it does no
      work. An agent that keeps the leg's actions at zero has three working legs.
    * it is a function of the action alone, so both engines compute it identically (a contact-based
      cost would inherit the engines' physics differences and need contact data the native rollout does
      not return), and it has the same form and units as brax's own control cost, 0.5 * sum(a^2).
    * it is smooth, so PPO can learn the target agent from it.

    Default weight 16.0 (per unit of squared action), calibrated on the shipped original agent
    (``experts/ant_original``): the penalty leaves the dynamics alone, so an agent's TLA return is
    its Ant return minus ``leg_penalty * S`` with S the episode's sum of a_0^2 + a_1^2 (about 119 for
    that agent). 16 gives that agent the thesis's relative drop, 1 - 1700/6000 = 72%. docs/bench.md
    has the measurements. It is a parameter: ``get_task("tla", leg_penalty=...)``.
    """

    ctrl_cost_weight: float = 0.5
    healthy_reward: float = 1.0
    healthy_z_range: tuple = (0.2, 1.0)
    reset_noise_scale: float = 0.1
    reset_qvel_noise: str = "normal"
    leg_penalty: float = 0.0
    penalised_actuators: tuple = (0, 1)

    def torso_pos(self, xp, q):
        return q[..., 0:3]  # free joint at the torso's origin: xpos[torso] = qpos[0:3]

    def observation(self, xp, q, qd, x_torso):
        return xp.concatenate([q[..., 2:], qd], axis=-1)

    def step_terms(self, xp, x_prev, x_torso, q, qd, action):
        forward = (x_torso[..., 0] - x_prev[..., 0]) / self.dt
        z = x_torso[..., 2]
        lo, hi = self.healthy_z_range
        healthy = xp.where(z < lo, 0.0, 1.0)
        healthy = xp.where(z > hi, 0.0, healthy)
        ctrl = self.ctrl_cost_weight * xp.sum(xp.square(action), axis=-1)
        idx = list(self.penalised_actuators)
        leg = self.leg_penalty * xp.sum(xp.square(action[..., idx]), axis=-1)
        reward = forward + self.healthy_reward - ctrl - leg
        return {"reward": reward, "done": 1.0 - healthy, "forward": forward, "ctrl_cost": ctrl, "leg_cost": leg}


@dataclasses.dataclass(frozen=True)
class HopperTask(Task):
    """brax's Hopper (brax/envs/hopper.py, default arguments), learned from scratch."""

    forward_reward_weight: float = 1.0
    ctrl_cost_weight: float = 1e-3
    healthy_reward: float = 1.0
    healthy_state_range: tuple = (-100.0, 100.0)
    healthy_z_range: tuple = (0.7, float("inf"))
    healthy_angle_range: tuple = (-0.2, 0.2)
    reset_noise_scale: float = 5e-3
    reset_qvel_noise: str = "uniform"
    torso_height: float = 1.25  # the torso body's z in hopper.xml; rootx/rootz slide from there

    def torso_pos(self, xp, q):
        zero = xp.zeros_like(q[..., 0])
        return xp.stack([q[..., 0], zero, self.torso_height + q[..., 1]], axis=-1)

    def observation(self, xp, q, qd, x_torso):
        # brax: position = q with q[1] replaced by the torso height, minus q[0]; velocity clipped to 10
        return xp.concatenate([x_torso[..., 2:3], q[..., 2:], xp.clip(qd, -10.0, 10.0)], axis=-1)

    def step_terms(self, xp, x_prev, x_torso, q, qd, action):
        forward = self.forward_reward_weight * (x_torso[..., 0] - x_prev[..., 0]) / self.dt
        z, angle = x_torso[..., 2], q[..., 2]
        state = xp.concatenate([q[..., 2:], qd], axis=-1)
        smin, smax = self.healthy_state_range
        healthy = xp.all((smin < state) & (state < smax), axis=-1)
        zmin, zmax = self.healthy_z_range
        healthy = healthy & (zmin < z) & (z < zmax)
        amin, amax = self.healthy_angle_range
        healthy = healthy & (amin < angle) & (angle < amax)
        ctrl = self.ctrl_cost_weight * xp.sum(xp.square(action), axis=-1)
        reward = forward + self.healthy_reward - ctrl
        done = 1.0 - healthy.astype(forward.dtype)
        return {"reward": reward, "done": done, "forward": forward, "ctrl_cost": ctrl}


TLA_LEG_PENALTY = 16.0

TASKS: dict[str, Task] = {
    "ant": AntTask(name="ant", asset="ant.xml", frame_skip=5, obs_size=27, action_size=8,
                   options=_ANT_MJX_OPTIONS),
    "tla": AntTask(name="tla", asset="ant.xml", frame_skip=5, obs_size=27, action_size=8,
                   options=_ANT_MJX_OPTIONS, leg_penalty=TLA_LEG_PENALTY),
    "hopper": HopperTask(name="hopper", asset="hopper.xml", frame_skip=4, obs_size=11, action_size=3),
}

# Which tasks an agent trained on a task is evaluated on (the manifest reports each).
RELATED = {"ant": ("ant", "tla"), "tla": ("tla", "ant"), "hopper": ("hopper",)}


def get_task(name: str | Task, **overrides: Any) -> Task:
    """A task by name, with parameters replaced (``get_task("tla", leg_penalty=2.0)``)."""
    if isinstance(name, Task):
        task = name
    else:
        if name not in TASKS:
            raise ConfigError(f"unknown task {name!r}: choose one of {', '.join(TASKS)}.{nearest(name, TASKS)}")
        task = TASKS[name]
    if overrides:
        fields = {f.name for f in dataclasses.fields(task)} - {"name", "asset", "obs_size", "action_size"}
        for k in overrides:
            if k not in fields:
                raise ConfigError(f"task {task.name!r} has no parameter {k!r}: its parameters are "
                                  f"{', '.join(sorted(fields))}.{nearest(k, fields)}")
        task = dataclasses.replace(task, **{k: _task_value(task, k, v) for k, v in overrides.items()})
    return task


def _task_value(task: Task, key: str, value: Any) -> Any:
    """``value`` for the task parameter ``key``, of the kind its default is (a number given as text, a
    truth value for a number, a list of the wrong length: a ConfigError naming the parameter)."""
    current = getattr(task, key)

    def kind_of(cur, v):
        if isinstance(cur, bool):
            return v if isinstance(v, bool) else None
        if isinstance(cur, (int, float)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(cur, int) and isinstance(v, float)):
                return None
            return type(cur)(v)
        if isinstance(cur, str):
            return v if isinstance(v, str) else None
        if isinstance(cur, tuple):
            if not isinstance(v, (list, tuple)) or len(v) != len(cur):
                return None
            items = [kind_of(c, x) for c, x in zip(cur, v)]
            return None if any(x is None for x in items) else tuple(items)
        return v

    out = kind_of(current, value)
    if out is None:
        raise ConfigError(f"task {task.name!r}, parameter {key!r}: expected a value like its default "
                          f"{_json_safe(current)!r}, got {value!r} (numbers unquoted, e.g. {key}: {_json_safe(current)})")
    return out


def _json_safe(v):
    if isinstance(v, float) and np.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, (tuple, list)):
        return type(v)(_json_safe(x) for x in v)
    return v


def _from_json(v):
    if v in ("inf", "-inf"):
        return float(v)
    if isinstance(v, (tuple, list)):
        return type(v)(_from_json(x) for x in v)
    return v


def task_from_dict(d: Mapping) -> Task:
    """Inverse of ``Task.to_dict`` (as stored in manifests)."""
    d = {k: _from_json(v) for k, v in d.items()}
    name = d.pop("name")
    base = get_task(name)
    d.pop("asset", None), d.pop("obs_size", None), d.pop("action_size", None)
    opts = d.pop("options", None)
    if opts is not None:
        d["options"] = tuple(opts.items())
    for k, v in list(d.items()):
        if isinstance(v, list):
            d[k] = tuple(v)
    return get_task(base, **d)


# -- model loading (cached per asset; mj_model() hands out copies) ------------------------------------


@lru_cache(maxsize=None)
def _load_brax_model(asset: str):
    from . import import_brax

    import_brax()
    from brax.io import mjcf  # brax's loader fuses bodies without joints: the model brax's envs use

    return mjcf.load_mjmodel(brax_asset(asset))


def _copy_model(model):
    import copy

    return copy.copy(model)


@lru_cache(maxsize=None)
def _init_qpos(asset: str) -> np.ndarray:
    import mujoco

    model = _load_brax_model(asset)
    for i in range(model.nnumeric):
        if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_NUMERIC, i) == "init_qpos":
            adr, size = model.numeric_adr[i], model.numeric_size[i]
            if size == model.nq:
                return np.array(model.numeric_data[adr:adr + size], dtype=np.float64)
    return np.array(model.qpos0, dtype=np.float64)
