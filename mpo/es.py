"""The one evolution-strategy driver (evosax underneath) that every search uses: objectives on the bench
(``mpo discover``) and mirror maps in ``mpo.rl``.

    spec = StrategySpec("open_es", population=256, sigma=0.03, sigma_decay=0.999, learning_rate=0.02)
    result = search(fitness, x0, spec, generations=256, seed=0, folder="runs/discover/x")

``fitness(population, keys, generation) -> (P,)`` scores a (P, d) population; higher is better (the
driver negates it for evosax, which minimises). ``generation`` counts from 0 (a resumed search passes
the checkpoint's next one), for a fitness that names files or seeds by it. ``keys[i]`` is the member's random key, and with antithetic sampling
(Open-ES: member i pairs with i + P/2) both members of a pair get the same key, so a pair differs
only in its perturbation's sign (common random numbers). A non-finite fitness (a diverged member)
becomes the worst of its generation, is counted in the statistics and does not stop the search.

With ``folder``, every generation appends its statistics to ``generations.jsonl`` (best, mean,
median, worst, sigma, non-finite count, wall seconds) and checkpoints the strategy's state
(``es_state.npz``: the state's leaves, never a pickle) with the generation and the key; calling
``search`` again on the folder resumes there (and logs "resuming at generation N of M") and ends where
an uninterrupted search ends. A checkpoint that cannot be read (truncated, not an npz, another
problem's) stops the search with a ``FileFormatError`` naming the file and what to do.

Table 7 of the MPO chapter is ``StrategySpec()``'s defaults: Open-ES with 128 antithetic pairs, sigma
0.03 decaying by 0.999 per generation, Adam at 0.02, centred-rank fitness shaping. ``shaping="pair_rank"``
is chapter 4's per-pair rank transform (L10500-10503): within each antithetic pair the better member
gets 1 and the other 0, so a pair contributes the sign of its difference, whatever the scale of the
task it was scored on (what a multi-task search needs).
"""

from __future__ import annotations

import functools
import json
import logging
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal

import numpy as np

from .errors import ConfigError, FileFormatError
from .run_folder import atomic_path

STRATEGIES = ("open_es", "snes", "sep_cma_es")
SHAPINGS = ("centered_rank", "pair_rank")

log = logging.getLogger("mpo.es")


def pair_rank_shaping(population, fitness, state, params):
    """Chapter 4's per-pair rank transform, in evosax's minimising convention: of members i and i + P/2
    (an antithetic pair) the lower fitness gets 0 and the other 1 (a tie: both 0.5)."""
    import jax.numpy as jnp

    half = fitness.shape[-1] // 2
    a, b = fitness[:half], fitness[half:]
    first = jnp.where(a < b, 0.0, jnp.where(a > b, 1.0, 0.5))
    return jnp.concatenate([first, 1.0 - first])


@dataclass(frozen=True)
class StrategySpec:
    name: Literal["open_es", "snes", "sep_cma_es"] = "open_es"
    population: int = 256
    sigma: float = 0.03  # initial standard deviation of the perturbations
    sigma_decay: float = 0.999  # per generation (Open-ES)
    learning_rate: float = 0.02  # Adam's, on the estimated gradient (Open-ES)
    shaping: Literal["centered_rank", "pair_rank"] = "centered_rank"  # Open-ES's fitness shaping

    def __post_init__(self):
        if self.name not in STRATEGIES:
            raise ConfigError(f"strategy: expected one of {', '.join(STRATEGIES)}, got {self.name!r}")
        if self.shaping not in SHAPINGS or (self.shaping == "pair_rank" and self.name != "open_es"):
            raise ConfigError(f"shaping: {', '.join(SHAPINGS)} ('pair_rank' needs open_es's antithetic pairs), "
                              f"got {self.shaping!r} with {self.name}")
        if self.population < 2 or (self.name == "open_es" and self.population % 2):
            raise ConfigError(f"population: expected an even number >= 2 (antithetic pairs), got {self.population}")
        if not (self.sigma > 0 and 0 < self.sigma_decay <= 1 and self.learning_rate > 0):
            raise ConfigError("sigma, learning_rate: expected numbers > 0; sigma_decay: a number in (0, 1]")


@dataclass
class SearchResult:
    mean: np.ndarray  # the strategy's mean after the last generation: the search's answer
    generations: list[dict]  # per-generation statistics (this call's and, when resumed, the earlier ones)


def make_strategy(spec: StrategySpec, x0):
    """The evosax strategy and its parameters for ``spec``, around the flat solution ``x0``."""
    import jax.numpy as jnp
    import optax
    from evosax.algorithms import SNES, Open_ES, Sep_CMA_ES

    x0 = jnp.asarray(x0, jnp.float32)
    if spec.name == "open_es":
        from evosax.core.fitness_shaping import centered_rank_fitness_shaping_fn

        shaping = pair_rank_shaping if spec.shaping == "pair_rank" else centered_rank_fitness_shaping_fn
        es = Open_ES(spec.population, x0, use_antithetic_sampling=True, optimizer=optax.adam(spec.learning_rate),
                     std_schedule=optax.exponential_decay(spec.sigma, 1, spec.sigma_decay), fitness_shaping_fn=shaping)
        return es, es.default_params
    if spec.name == "snes":
        es = SNES(spec.population, x0)
        return es, es.default_params.replace(std_init=spec.sigma)
    es = Sep_CMA_ES(spec.population, x0)
    return es, es.default_params.replace(std_init=spec.sigma)


@functools.lru_cache(maxsize=16)
def compiled_strategy(spec: StrategySpec, shape: tuple[int, ...]):
    """``make_strategy``'s strategy and parameters with its jitted ask and tell, built once per process for
    each spec and size: evosax reads the solution only for its shape, and compiling ask and tell is most
    of a short search's time, which a script running hundreds of searches (benchmarks/null_search.py)
    would otherwise pay every time."""
    import jax

    es, params = make_strategy(spec, np.zeros(shape, np.float32))
    return es, params, jax.jit(es.ask), jax.jit(es.tell)


def member_keys(key, spec: StrategySpec):
    """One key per member; antithetic partners (i, i + P/2) share theirs under Open-ES."""
    import jax
    import jax.numpy as jnp

    if spec.name == "open_es":
        half = jax.random.split(key, spec.population // 2)
        return jnp.concatenate([half, half])
    return jax.random.split(key, spec.population)


def _save_state(path: Path, state, generation: int, key) -> None:
    import jax

    leaves = jax.tree_util.tree_leaves(state)
    arrays = {f"leaf_{i:04d}": np.asarray(x) for i, x in enumerate(leaves)}
    arrays["generation"] = np.asarray(generation)
    arrays["key"] = np.asarray(jax.random.key_data(key))
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)


def _load_state(path: Path, template):
    import jax
    import jax.numpy as jnp

    leaves, treedef = jax.tree_util.tree_flatten(template)
    try:
        with np.load(path, allow_pickle=False) as z:
            if sum(k.startswith("leaf_") for k in z.files) != len(leaves):
                raise FileFormatError(f"{path}: a checkpoint of another strategy or problem size; use another folder")
            restored = [jnp.asarray(z[f"leaf_{i:04d}"], dtype=jnp.asarray(t).dtype) for i, t in enumerate(leaves)]
            return (jax.tree_util.tree_unflatten(treedef, restored), int(z["generation"]),
                    jax.random.wrap_key_data(jnp.asarray(z["key"])))
    except (zipfile.BadZipFile, ValueError, KeyError, OSError, EOFError) as e:
        # A checkpoint is written atomically, so a damaged one was damaged afterwards (disk, copy, hand).
        raise FileFormatError(
            f"{path}: the search's checkpoint cannot be read ({type(e).__name__}: {e}). Delete this file to start "
            f"the search again from generation 0 (it is seeded: the same generations come out again), or delete "
            f"the run's output folder to start the whole run afresh") from None


def generation_stats(fitness: np.ndarray, sigma, wall_s: float, generation: int) -> dict:
    finite = fitness[np.isfinite(fitness)]
    stat = (lambda f: float(f(finite))) if finite.size else (lambda f: None)
    return {"generation": generation, "best": stat(np.max), "mean": stat(np.mean), "median": stat(np.median),
            "worst": stat(np.min), "non_finite": int(fitness.size - finite.size),
            "sigma": float(np.mean(np.asarray(sigma))), "wall_s": round(wall_s, 3)}


def search(fitness: Callable, x0, spec: StrategySpec, generations: int, seed: int = 0, folder=None,
           on_generation: Callable[[int, np.ndarray, dict], None] | None = None,
           show_progress: bool = True, writer: bool | None = None) -> SearchResult:
    """Run (or resume, from ``folder``) ``generations`` generations; see the module docstring.
    ``on_generation(generation, mean, stats)`` runs after each (e.g. to write the current mean as a file).

    Several processes (``mpo.distributed``) run this same loop; ``fitness`` returns the gathered
    fitness of the whole population on each, so every process makes the same update, and only the
    ``writer`` (default: process 0) writes the folder's files."""
    import jax
    import jax.numpy as jnp

    from . import distributed

    writer = distributed.is_writer() if writer is None else writer

    x0 = np.asarray(x0, np.float32)
    es, params, ask, tell = compiled_strategy(spec, x0.shape)
    key = jax.random.key(seed)
    key, init_key = jax.random.split(key)
    state = es.init(init_key, jnp.asarray(x0), params)
    start, history = 0, []
    folder = Path(folder) if folder is not None else None
    if folder is not None:
        if writer:
            folder.mkdir(parents=True, exist_ok=True)
        ckpt, log_path = folder / "es_state.npz", folder / "generations.jsonl"
        if ckpt.exists():
            state, start, key = _load_state(ckpt, state)
            if start < generations:
                log.info("resuming at generation %d of %d (from %s)", start, generations, ckpt)
            else:
                log.info("all %d generations are done (%s); nothing left to search", generations, ckpt)
            if log_path.exists():  # keep the lines of the generations the checkpoint holds
                history = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()][:start]
    bar = None
    if show_progress and writer:
        from tqdm import tqdm

        bar = tqdm(total=generations, initial=start, unit="gen", desc=f"{spec.name} x{spec.population}")
    for g in range(start, generations):
        t0 = time.perf_counter()
        key, k_ask, k_eval, k_tell = jax.random.split(key, 4)
        population, state = ask(k_ask, state, params)
        fit = np.asarray(fitness(population, member_keys(k_eval, spec), g), dtype=np.float64)
        if fit.shape != (spec.population,):
            raise ValueError(f"fitness returned shape {fit.shape}, expected ({spec.population},)")
        worst = np.min(fit[np.isfinite(fit)]) if np.isfinite(fit).any() else 0.0
        shaped = np.where(np.isfinite(fit), fit, worst - 1.0)  # a diverged member ranks last
        state, _ = tell(k_tell, population, -jnp.asarray(shaped, jnp.float32), state, params)  # evosax minimises
        stats = generation_stats(fit, getattr(state, "std", 0.0), time.perf_counter() - t0, g)
        history.append(stats)
        if folder is not None and writer:
            _save_state(folder / "es_state.npz", state, g + 1, key)
            with atomic_path(folder / "generations.jsonl") as tmp:
                tmp.write_text("".join(json.dumps(h) + "\n" for h in history))
        if on_generation is not None:
            on_generation(g, np.asarray(es.get_mean(state)), stats)
        if bar is not None:
            bar.set_postfix(best=stats["best"], mean=stats["mean"])
            bar.update(1)
    if bar is not None:
        bar.close()
    return SearchResult(np.asarray(es.get_mean(state)), history)
