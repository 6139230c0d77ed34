"""Preference datasets of known quality: trajectory pools from two agents, judged by a Bradley-Terry judge.

Section 4.1 of the MPO chapter: each row holds two trajectories of the same length limit, started from
the same state, each produced by one of two agents (``good``: TLA's target agent or Hopper's expert;
``bad``: TLA's original agent or Hopper's bad agent). A Bradley-Terry judge on the true return picks
the chosen one:

    P(first is chosen) = sigmoid((R_first - R_second) / temperature)

and the label is sampled from that probability (``temperature`` in units of return; as it goes to 0
the judge always prefers the higher return). Three settings:

* ``base``:  one trajectory from each agent, in random order;
* ``noisy``: the base pool and judge, then each label flipped with probability ``flip``;
* ``mixed``: each trajectory from an agent drawn at random (about 25% good-good, 50% mixed, 25% bad-bad).

``base`` and every ``noisy`` setting share one trajectory pool (noise changes labels, not trajectories);
``mixed`` has its own pool. Everything is drawn from ``numpy.random.SeedSequence(seed)`` children, so a
dataset is a function of (task, agents, rows, length, temperature, seed) and of the mujoco and numpy
versions: the same recipe and seed give the same bytes, on this machine and on other x86-64 machines
with AVX2 and FMA, the same glibc (MuJoCo calls its libm) and the same versions (docs/bench.md,
"Reproducibility"). What makes that hold:

* the policies run ``exact_math.forward_reproducible`` (IEEE basic operations in a fixed order), not BLAS
  and numpy's SIMD functions, whose last bits depend on the CPU and which MuJoCo's chaotic dynamics
  grow into different trajectories;
* each trajectory draws its action noise from its own slot of one draw per step for all of the batch's
  environments, so a trajectory that ended differently elsewhere does not shift the others' noise;
* ``mujoco.rollout`` steps each environment on one thread from its own state: the thread count
  (``nthread``) does not change a bit (tests/test_bench_reproducibility.py);
* the judge uses ``exact_math.tanh_reproducible``.

Trajectories come from the native engine (``bench_mujoco.native``) with stochastic policies, so two
trajectories from one start state differ.

On disk (one folder per pool, under the cache; docs/bench.md):

    pool.npz        obs (N, 2, T, obs) float32      observation before each action (zero after the end)
                    raw_action (N, 2, T, act) float32  pre-tanh action u; the action is tanh(u)
                    length (N, 2) int32              steps before termination or T
                    returns (N, 2) float64           true return on the task
                    agent (N, 2) int8                0 = good, 1 = bad (which agent produced it)
                    start_qpos (N, nq), start_qvel (N, nv) float64   the shared start state of each row
    labels_<setting>.npz  chosen (N,) int8           0 or 1: which of the two is the chosen one
                    p_first (N,) float64             the judge's P(first is chosen)
                    flipped (N,) bool                the label was flipped by the noise
    dataset.json    format tag, the spec below, agents (folders and sha256 of their policy files),
                    per-setting statistics (agreement with the higher return, pair types), provenance
    DONE            written last: a folder without it is incomplete and is rebuilt

``np.load`` is always called with ``allow_pickle=False``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import shutil
import time
import zipfile
from pathlib import Path
from typing import Literal, Mapping

import numpy as np

from mpo.errors import ConfigError, FileFormatError
from mpo.recipe import SAFE_NAME
from mpo.run_folder import atomic_path, is_done, mark_done, replace_dir, temporary_dir
from mpo.statistics import mean_se

log = logging.getLogger("bench_mujoco.dataset")

FORMAT = "mpo-bench-dataset/1"
GOOD, BAD = 0, 1
# What produced a pool's bytes besides its spec; part of the cache key, so that a pool rolled by other
# code or another mujoco/numpy version is not reused. Bump it when generate_pool's output changes.
GENERATOR = "reproducible-forward/2"


def _versions() -> str:
    import mujoco

    return f"{GENERATOR} mujoco {mujoco.__version__} numpy {np.__version__}"


@dataclasses.dataclass(frozen=True)
class Setting:
    """One column of a results table: which pool, and how labels are corrupted. The one type for a
    setting: a recipe's ``settings`` entries are these (``bench_mujoco.recipe``), and so are a
    dataset's label files' keys."""

    name: str
    kind: Literal["base", "noisy", "mixed"]
    flip: float = 0.0  # noisy: probability of flipping each label

    def __post_init__(self):
        if not SAFE_NAME.fullmatch(self.name) or ".." in self.name:
            raise ConfigError(f"name: letters, digits, '_', '.' or '-' (it names a folder), got {self.name!r}")
        if self.kind not in ("base", "noisy", "mixed"):
            raise ConfigError(f"kind: base, noisy or mixed, got {self.kind!r}")
        if self.kind == "noisy" and not 0.0 < self.flip < 1.0:
            raise ConfigError(f"flip: a noisy setting needs a flip probability in (0, 1), got {self.flip}")
        if self.kind != "noisy" and self.flip:
            raise ConfigError(f"flip: only noisy settings flip labels (this one is {self.kind!r}); remove flip")

    @property
    def pool(self) -> str:
        return "mixed" if self.kind == "mixed" else "base"


@dataclasses.dataclass(frozen=True)
class PoolSpec:
    """Everything a trajectory pool depends on (its cache key)."""

    task: dict  # Task.to_dict()
    good: str  # sha256 of the good agent's policy.safetensors
    bad: str
    pool: str  # base | mixed
    rows: int
    trajectory_length: int
    seed: int
    generator: str = ""  # _versions(): the code and library versions the trajectories depend on

    def key(self) -> str:
        text = json.dumps(dataclasses.asdict(self), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# -- the judge -----------------------------------------------------------------------------------------


def bradley_terry(returns: np.ndarray, temperature: float, rng: np.random.Generator):
    """(chosen index (N,), P(first chosen) (N,)) for returns (N, 2) under a Bradley-Terry judge."""
    gap = returns[:, 0] - returns[:, 1]
    diff = gap / temperature if temperature > 0 else np.where(gap > 0, np.inf, np.where(gap < 0, -np.inf, 0.0))
    from .exact_math import tanh_reproducible  # numpy's tanh differs in the last bit between CPUs

    p_first = 0.5 * (1.0 + tanh_reproducible(0.5 * np.nan_to_num(diff, posinf=1e3, neginf=-1e3)))  # sigmoid
    p_first = np.where(returns[:, 0] == returns[:, 1], 0.5, p_first)
    first = rng.random(returns.shape[0]) < p_first
    return np.where(first, 0, 1).astype(np.int8), p_first


def label(returns: np.ndarray, setting: Setting, temperature: float, seed: int) -> dict:
    """The labels of one setting for a pool's returns: judge, then (noisy) flips.

    The judge's draws depend on (seed, pool) only, so the base and every noisy setting start from the
    same judgements; the flips depend on (seed, flip probability)."""
    judge_rng = np.random.default_rng(np.random.SeedSequence([seed, 1, _salt(setting.pool)]))
    chosen, p_first = bradley_terry(returns, temperature, judge_rng)
    flipped = np.zeros(returns.shape[0], bool)
    if setting.kind == "noisy" and setting.flip > 0:
        flip_rng = np.random.default_rng(np.random.SeedSequence([seed, 2, _salt(f"{setting.flip:.6g}")]))
        flipped = flip_rng.random(returns.shape[0]) < setting.flip
        chosen = np.where(flipped, 1 - chosen, chosen).astype(np.int8)
    return {"chosen": chosen, "p_first": p_first, "flipped": flipped}


def _salt(text: str) -> int:
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16)


# -- generating pools -----------------------------------------------------------------------------------


def generate_pool(task, good, bad, pool: str, rows: int, trajectory_length: int, seed: int,
                  nthread: int | None = None, show_progress: bool = True) -> dict:
    """Roll the trajectories of a pool. ``good``/``bad``: (params, PolicyConfig) of the two agents."""
    from .native import NativeEngine, run_episodes
    from .numpy_policies import NumpyPolicy

    ss = np.random.SeedSequence([seed, 0, 0 if pool == "base" else 1])
    start_ss, assign_ss, act_ss = ss.spawn(3)
    assign_rng = np.random.default_rng(assign_ss)
    if pool == "base":  # one of each agent, in random order
        first_good = assign_rng.random(rows) < 0.5
        agent = np.stack([np.where(first_good, GOOD, BAD), np.where(first_good, BAD, GOOD)], 1).astype(np.int8)
    elif pool == "mixed":
        agent = (assign_rng.random((rows, 2)) < 0.5).astype(np.int8)
    else:
        raise ConfigError(f"unknown pool {pool!r}: base or mixed")
    with NativeEngine(task, nthread=nthread) as eng:
        start = eng.reset(np.random.default_rng(start_ss), rows)
        T = int(trajectory_length)
        out = {"obs": np.zeros((rows, 2, T, eng.task.obs_size), np.float32),
               "raw_action": np.zeros((rows, 2, T, eng.task.action_size), np.float32),
               "length": np.zeros((rows, 2), np.int32), "returns": np.zeros((rows, 2)),
               "agent": agent, "start_qpos": start.qpos.copy(), "start_qvel": start.qvel.copy()}
        # Both slots of every row, one batch per agent: row i's slot j starts from start state i.
        for a_id, slot_rng in zip((GOOD, BAD), np.random.default_rng(act_ss).spawn(2)):
            rr, jj = np.nonzero(agent == a_id)
            if rr.size == 0:
                continue
            # n_envs: every step draws noise for all rr.size trajectories, each taking its own slot
            policy = NumpyPolicy(*(good if a_id == GOOD else bad), n_envs=rr.size)
            res = run_episodes(eng, policy, rr.size, slot_rng, T, start=(start.qpos[rr], start.qvel[rr]),
                               record=True, show_progress=show_progress)
            out["obs"][rr, jj] = np.swapaxes(res["obs"][:T], 0, 1)
            out["raw_action"][rr, jj] = np.swapaxes(res["raw_action"], 0, 1)
            out["length"][rr, jj] = res["length"]
            out["returns"][rr, jj] = res["return"]
    # zero everything after each trajectory's end (run_episodes leaves the last observation there)
    steps = np.arange(T)[None, None, :]
    dead = steps >= out["length"][..., None]
    out["obs"][dead] = 0.0
    out["raw_action"][dead] = 0.0
    if not (np.isfinite(out["obs"]).all() and np.isfinite(out["raw_action"]).all() and np.isfinite(out["returns"]).all()):
        raise FileFormatError("generated trajectories contain NaN or inf (a policy or the simulation diverged)")
    return out


def load_agent(folder):
    from .checkpoint import load_checkpoint

    params, config, manifest = load_checkpoint(folder)
    return params, config, manifest


def build_pool(cache_dir, task, good_dir, bad_dir, pool: str, rows: int, trajectory_length: int, seed: int,
               settings: list[Setting], temperature: float, nthread: int | None = None) -> Path:
    """The pool's folder in ``cache_dir``, generated (and labelled for ``settings``) unless cached."""
    from mpo.provenance import run_info
    from mpo.run_folder import write_json_atomic

    from .tasks import get_task

    task = get_task(task)
    good_sha = file_sha256(Path(good_dir) / "policy.safetensors")
    bad_sha = file_sha256(Path(bad_dir) / "policy.safetensors")
    spec = PoolSpec(task.to_dict(), good_sha, bad_sha, pool, int(rows), int(trajectory_length), int(seed), _versions())
    folder = Path(cache_dir) / f"{task.name}-{pool}-{spec.key()}"
    if not is_done(folder):
        if folder.exists():
            log.info("%s is incomplete (no DONE): rebuilding it", folder)
            shutil.rmtree(folder)
        tmp = temporary_dir(folder)
        tmp.mkdir(parents=True)
        t0 = time.time()
        good, bad = load_agent(good_dir), load_agent(bad_dir)
        log.info("generating %s pool: %d rows x 2 trajectories of up to %d steps", pool, rows, trajectory_length)
        data = generate_pool(task, good[:2], bad[:2], pool, rows, trajectory_length, seed, nthread)
        np.savez(tmp / "pool.npz", **data)
        doc = run_info(format=FORMAT, spec=dataclasses.asdict(spec), wall_s=round(time.time() - t0, 1),
                       agents={"good": {"folder": str(good_dir), "sha256": good_sha, "label": good[2].get("label")},
                               "bad": {"folder": str(bad_dir), "sha256": bad_sha, "label": bad[2].get("label")}},
                       returns={name: _stats(data["returns"][data["agent"] == a]) for name, a in (("good", GOOD), ("bad", BAD))},
                       steps=int(data["length"].sum()), labels={})
        write_json_atomic(tmp / "dataset.json", doc)
        mark_done(tmp)
        replace_dir(tmp, folder)
        log.info("wrote %s (%.0f s, %d env steps)", folder, time.time() - t0, doc["steps"])
    else:
        log.info("reusing cached pool %s", folder)
    ensure_labels(folder, settings, temperature, seed)
    return folder


def _stats(x) -> dict:
    x = np.asarray(x, np.float64)
    if x.size == 0:
        return {"n": 0}
    mean, se = mean_se(x)
    return {"n": int(x.size), "mean": mean, "se": se, "min": float(x.min()), "max": float(x.max())}


def labels_name(setting: Setting, temperature: float) -> str:
    return f"labels_{setting.name}_T{temperature:g}.npz"


def ensure_labels(folder: Path, settings: list[Setting], temperature: float, seed: int) -> None:
    """Write each setting's label file (cheap: the judge runs on stored returns)."""
    from mpo.run_folder import write_json_atomic

    pool = read_pool(folder, arrays=("returns", "agent"))
    doc = json.loads((folder / "dataset.json").read_text())
    changed = False
    for s in settings:
        name = labels_name(s, temperature)
        known = doc["labels"].get(name, {})
        if (folder / name).exists() and known.get("setting") == dataclasses.asdict(s) and known.get("temperature") == temperature:
            continue  # labelled already for this very setting (a same-named one with another kind or flip is relabelled)
        lab = label(pool["returns"], s, temperature, seed)
        with atomic_path(folder / name) as tmp, open(tmp, "wb") as f:
            np.savez(f, **lab)
        better = pool["returns"][np.arange(len(lab["chosen"])), lab["chosen"]] >= pool["returns"][np.arange(len(lab["chosen"])), 1 - lab["chosen"]]
        pair = pool["agent"].sum(1)  # 0 good-good, 1 mixed, 2 bad-bad
        doc["labels"][name] = {"setting": dataclasses.asdict(s), "temperature": temperature,
                               "chosen_has_higher_return": float(better.mean()),
                               "flipped": float(lab["flipped"].mean()),
                               "chosen_from_good_agent": float((pool["agent"][np.arange(len(lab["chosen"])), lab["chosen"]] == GOOD).mean()),
                               "pairs": {"good-good": int((pair == 0).sum()), "good-bad": int((pair == 1).sum()),
                                         "bad-bad": int((pair == 2).sum())}}
        changed = True
    if changed:
        write_json_atomic(folder / "dataset.json", doc)


POOL_ARRAYS = {"obs": 4, "raw_action": 4, "length": 2, "returns": 2, "agent": 2, "start_qpos": 2, "start_qvel": 2}


def read_pool(folder, arrays=tuple(POOL_ARRAYS)) -> dict:
    """The pool's arrays, checked (shapes, finiteness). Never unpickles."""
    folder = Path(folder)
    file = folder / "pool.npz"
    if not is_done(folder):
        raise FileFormatError(f"{folder}: incomplete dataset (no DONE file); delete the folder and run again")
    try:
        with np.load(file, allow_pickle=False) as z:
            out = {k: z[k] for k in arrays}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:  # a truncated or damaged npz
        raise FileFormatError(f"{file}: not a readable bench dataset ({e}); delete {folder} and run again") from None
    n = out[arrays[0]].shape[0]
    for k, v in out.items():
        if v.ndim != POOL_ARRAYS[k] or v.shape[0] != n:
            raise FileFormatError(f"{file}: array {k} has shape {v.shape}; expected {POOL_ARRAYS[k]} dimensions and {n} rows")
        if v.dtype.kind == "f" and not np.isfinite(v).all():
            bad = int(np.nonzero(~np.isfinite(v.reshape(n, -1)).all(1))[0][0])
            raise FileFormatError(f"{file}: array {k} has NaN or inf in row {bad}; delete {folder} and run again")
    return out


def read_labels(folder, setting: Setting, temperature: float) -> dict:
    file = Path(folder) / labels_name(setting, temperature)
    try:
        with np.load(file, allow_pickle=False) as z:
            out = {k: z[k] for k in ("chosen", "p_first", "flipped")}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:  # a truncated or damaged npz
        raise FileFormatError(f"{file}: not a readable label file ({e})") from None
    if not np.isin(out["chosen"], (0, 1)).all():
        row = int(np.nonzero(~np.isin(out["chosen"], (0, 1)))[0][0])
        raise FileFormatError(f"{file}: row {row}: chosen must be 0 or 1, got {out['chosen'][row]}")
    return out


def preference_arrays(pool: Mapping, labels: Mapping) -> dict:
    """Chosen/rejected arrays for training: obs_c, raw_c, len_c, obs_r, raw_r, len_r (numpy)."""
    rows = np.arange(labels["chosen"].shape[0])
    c = labels["chosen"].astype(np.int64)
    r = 1 - c
    return {"obs_c": pool["obs"][rows, c], "raw_c": pool["raw_action"][rows, c], "len_c": pool["length"][rows, c],
            "obs_r": pool["obs"][rows, r], "raw_r": pool["raw_action"][rows, r], "len_r": pool["length"][rows, r]}
