"""Experts: brax PPO on the MJX engine, with periodic checkpoints and an honest manifest.

``train_expert(...)`` calls ``brax.training.agents.ppo.train`` on ``mjx_env.make_env(task)`` with brax's
default networks (policy (32,)x4, value (256,)x5, swish, tanh-squashed normal, observation normaliser).
brax calls ``policy_params_fn`` after every training epoch (``num_evals - 1`` of them): there we write a
checkpoint (our safetensors format, never pickle) and stop cleanly once the wall-clock budget is spent.
At the end the policy is evaluated (``bench_mujoco.evaluate``: 100 episodes on each related task and
engine) and the manifest records task, steps, wall time, hardware, seed, PPO settings, the training
curve and mean +- standard error of return. ``mpo bench evaluate DIR`` redoes the evaluation alone.

Output folder:
    policy.safetensors, value.safetensors, manifest.json    the latest (finally: the last) policy
    checkpoints/step_<steps>/policy.safetensors, manifest.json   every checkpoint (policy only)
    training_log.jsonl                                       brax's training metrics, one JSON per line
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import platform
import time
from pathlib import Path
from typing import Any

from mpo.errors import ConfigError

from .tasks import RELATED, get_task

log = logging.getLogger("bench_mujoco.experts")


@dataclasses.dataclass
class PPOSettings:
    """brax PPO settings. Defaults: brax's published Ant settings, scaled to a 2-core CPU
    (1024 environments, 8 unrolls of 5 steps per update: 40960 env steps per training step)."""

    num_timesteps: int = 50_000_000
    num_envs: int = 1024
    batch_size: int = 512
    num_minibatches: int = 16
    unroll_length: int = 5
    num_updates_per_batch: int = 4
    discounting: float = 0.97
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-2
    reward_scaling: float = 10.0
    normalize_observations: bool = True
    episode_length: int = 1000
    num_checkpoints: int = 50  # brax's num_evals - 1: checkpoints (and stop checks) during training
    max_grad_norm: float | None = None

    def brax_kwargs(self) -> dict:
        d = dataclasses.asdict(self)
        d["num_evals"] = d.pop("num_checkpoints") + 1
        return d


# PPO settings per task (overridable from the command line).
DEFAULTS = {
    "ant": PPOSettings(),
    "tla": PPOSettings(),
    "hopper": PPOSettings(num_timesteps=20_000_000, num_envs=512, batch_size=256, num_minibatches=16,
                          unroll_length=20, discounting=0.99, learning_rate=3e-4, entropy_cost=1e-3,
                          reward_scaling=1.0, num_checkpoints=40),
}


class _Stop(Exception):
    """Raised from brax's callback once the wall-clock budget is spent (after a checkpoint)."""


def hardware() -> dict:
    import jax

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    return {"cpu": cpu, "cpu_count": os.cpu_count(), "jax_backend": jax.default_backend(),
            "jax_devices": [str(d) for d in jax.devices()], "nice": os.nice(0)}


def train_expert(task: str, out, seed: int = 0, ppo: PPOSettings | None = None,
                 max_wall_s: float | None = None, task_overrides: dict | None = None,
                 eval_episodes: int = 100, eval_engines=("mujoco", "mjx"), label: str | None = None,
                 init=None) -> dict:
    """Train a PPO agent on ``task`` into folder ``out``; returns the final manifest.

    ``init``: a checkpoint folder to start from (policy, normaliser and, when the folder has
    ``value.safetensors``, the value network) instead of brax's random initialisation. The TLA target
    agent is trained this way from the original agent: the same starting point the thesis's TLA
    agents adapt from."""
    import numpy as np

    from . import import_brax

    import_brax()
    from brax.training.agents.ppo import train as brax_ppo
    from tqdm import tqdm

    from mpo.provenance import run_info
    from mpo.run_folder import write_json_atomic

    from . import brax_params, checkpoint, mjx_env
    from .policy import PolicyConfig

    task_obj = get_task(task, **(task_overrides or {}))
    ppo = ppo or dataclasses.replace(DEFAULTS.get(task_obj.name, PPOSettings()))
    if ppo.batch_size * ppo.num_minibatches % ppo.num_envs:
        raise ConfigError(f"batch_size * num_minibatches ({ppo.batch_size} * {ppo.num_minibatches}) "
                          f"must be a multiple of num_envs ({ppo.num_envs}); change one of them")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = mjx_env.make_env(task_obj)
    config = PolicyConfig(obs_size=task_obj.obs_size, action_size=task_obj.action_size,
                              normalize_observations=ppo.normalize_observations)
    restore = None
    init_info = None
    if init is not None:
        ip, iconfig, iman = checkpoint.load_checkpoint(init)
        if (iconfig.obs_size, iconfig.action_size) != (config.obs_size, config.action_size):
            raise ConfigError(f"--init {init}: its policy is for obs {iconfig.obs_size} / action "
                              f"{iconfig.action_size}, task {task_obj.name} needs {config.obs_size} / {config.action_size}")
        ivalue = checkpoint.load_value(init)
        restore = brax_params.to_brax(ip, iconfig, ivalue, count=int(iman.get("steps") or 0))
        if restore[2] is None:
            restore = (restore[0], restore[1])
        init_info = {"folder": str(init), "label": iman.get("label"), "steps": iman.get("steps"),
                     "task": (iman.get("task") or {}).get("name"), "value_restored": ivalue is not None}
    t0 = time.time()
    base = {
        "kind": "bench-expert", "label": label or task_obj.name, "task": task_obj.to_dict(), "seed": seed,
        "trainer": "brax.training.agents.ppo.train", "engine": "mjx", "ppo": dataclasses.asdict(ppo),
        "hardware": hardware(), "max_wall_s": max_wall_s, "init": init_info,
    }
    curve: list[dict] = []
    state: dict[str, Any] = {"steps": 0, "checkpoints": 0}
    log_path = out / "training_log.jsonl"
    bar = tqdm(total=ppo.num_timesteps, unit="step", unit_scale=True, mininterval=30, desc=f"PPO {task_obj.name}")

    def progress_fn(step, metrics):
        row = {"step": int(step), "wall_s": round(time.time() - t0, 1)}
        for k, v in metrics.items():
            try:
                row[k] = float(np.asarray(v))
            except (TypeError, ValueError):
                continue
        if "sum_reward" in row or "episode/sum_reward" in row:
            curve.append({"step": row["step"], "wall_s": row["wall_s"],
                          "train_return": row.get("sum_reward", row.get("episode/sum_reward"))})
        with open(log_path, "a") as f:
            f.write(json.dumps(row) + "\n")

    def manifest(status: str, **more) -> dict:
        return run_info(**base, status=status, steps=int(state["steps"]), wall_s=round(time.time() - t0, 1),
                        checkpoints=state["checkpoints"], training_curve=curve[-200:], **more)

    def policy_params_fn(step, make_policy, params):
        step = int(step)
        bar.update(step - bar.n)
        state["steps"] = step
        if step == 0:
            return
        p, v = brax_params.from_brax(params, config)
        doc = manifest("training")
        checkpoint.save_checkpoint(out / "checkpoints" / f"step_{step:09d}", p, config, doc)
        checkpoint.save_checkpoint(out, p, config, doc, value=v)
        state["checkpoints"] += 1
        state["final"] = p
        log.info("checkpoint at %d steps (%.0f s); last training return %s", step, time.time() - t0,
                 curve[-1]["train_return"] if curve else "n/a")
        if max_wall_s is not None and time.time() - t0 > max_wall_s:
            raise _Stop()

    status = "finished"
    kw = ppo.brax_kwargs()
    if restore is not None:
        kw.update(restore_params=restore, restore_value_fn=len(restore) > 2)
    try:
        brax_ppo.train(environment=env, seed=seed, progress_fn=progress_fn, policy_params_fn=policy_params_fn,
                  run_evals=False, log_training_metrics=True,
                  training_metrics_steps=max(ppo.num_envs * ppo.unroll_length * 50, 100_000), **kw)
    except _Stop:
        status = "stopped: wall-clock budget spent"
        log.info("wall-clock budget of %.0f s spent at %d steps", max_wall_s, state["steps"])
    finally:
        bar.close()
    train_wall = round(time.time() - t0, 1)
    if "final" not in state:
        raise ConfigError(f"training stopped before its first checkpoint ({state['steps']} steps): "
                          f"raise max_wall_s or lower num_timesteps / num_checkpoints")
    doc = manifest(status, train_wall_s=train_wall, evaluation="pending")
    write_json_atomic(out / "manifest.json", {**json.loads((out / "manifest.json").read_text()), **doc})
    try:
        return evaluate_into_manifest(out, episodes=eval_episodes, engines=eval_engines, seed=seed)
    except Exception as e:  # the checkpoint stands; the manifest says how to finish the evaluation
        log.exception("evaluation failed")
        man = json.loads((out / "manifest.json").read_text())
        man["evaluation"] = f"failed ({type(e).__name__}: {e}); run `mpo bench evaluate {out}`"
        write_json_atomic(out / "manifest.json", man)
        return man


def evaluate_into_manifest(folder, episodes: int = 100, engines=("mujoco", "mjx"), seed: int = 0,
                           tasks=None, modes=("stochastic", "deterministic")) -> dict:
    """Evaluate the checkpoint in ``folder`` on each related task and engine; write the returns into its
    manifest (key ``returns``: task -> engine -> mode -> mean, se, n, mean_length)."""
    from mpo.run_folder import write_json_atomic

    from . import checkpoint, evaluate

    params, config, man = checkpoint.load_checkpoint(folder)
    task_name = (man.get("task") or {}).get("name")
    tasks = tasks or RELATED.get(task_name, (task_name,))
    results: dict = dict(man.get("returns") or {})
    t0 = time.time()
    errors = []
    for t in tasks:
        for engine in engines:
            for mode in modes:
                if engine == "mjx" and mode == "deterministic":
                    continue  # the mjx figure is the parity check of the stochastic policy; native covers both
                try:
                    r = evaluate.evaluate(params, config, t, engine=engine, episodes=episodes, seed=seed,
                                          deterministic=(mode == "deterministic"))
                except Exception as e:  # recorded, not hidden: the manifest says what failed
                    log.exception("evaluation on %s/%s failed", t, engine)
                    errors.append(f"{t}/{engine}/{mode}: {type(e).__name__}: {e}")
                    continue
                results.setdefault(t, {}).setdefault(engine, {})[mode] = r
                log.info("%s on %s (%s, %s): %.1f +- %.1f over %d episodes", task_name, t, engine, mode,
                         r["mean"], r["se"], r["n"])
    man["returns"] = results
    man["evaluation"] = {"episodes": episodes, "seed": seed, "wall_s": round(time.time() - t0, 1),
                         "errors": errors, "note": "mean +- standard error of the undiscounted return of "
                         "1000-step episodes (fewer if the task terminates); stochastic = actions sampled "
                         "from the tanh-normal policy, deterministic = tanh(mean)"}
    write_json_atomic(Path(folder) / "manifest.json", man)
    return man
