"""``mpo bench RECIPE``: datasets -> offline training of every cell -> evaluation -> table and plot.

A cell is one (setting, objective) pair of the table: ``training.agents`` agents trained together
(``bench_mujoco.offline``) on the setting's dataset, then each evaluated on the task over
``evaluation.episodes`` episodes from the same start states. Read top to bottom, ``run`` is the whole
comparison.

Run folder (``output_dir``):
    resolved_recipe.yaml        the recipe with every default and stage plan spelled out
    run.json                    versions, seed, argv, git commit, machine (``mpo.provenance``)
    datasets.json               each setting's dataset folder (in the cache), label file and statistics
    agents.json                 the two dataset agents' returns on the same evaluation starts
    cells/<setting>/<objective>/  params.safetensors (stacked agents), metrics.json (training curves per
                                agent and epoch), returns.json (per agent and episode), DONE; or FAILED
                                when an agent's loss or gradient was not finite (where, and why)
    results.json, results.csv   per cell and per agent; timings, agents trained per minute
    table.md, table.csv         Table-1 layout: rows objectives, columns settings, mean +- SE over agents
    plot.png                    the same as bars with standard errors, the two agents as lines
    DONE                        written last (``mpo.run_folder``: the one DONE format, JSON)

Running the same recipe again resumes: finished cells (with DONE) are read back, not retrained. A
folder holding a different recipe is refused, naming the first differences. A cell whose training
diverges (a non-finite loss or gradient in any agent: LPO's unbounded margin on trajectory pairs) is a
result of the bench, as in ``bench_llm``: recorded (the cell's FAILED, ``results.json``'s ``diverged``),
marked in the table with its reason below it, not retrained on a rerun; the other cells go on.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from mpo.errors import ConfigError
from mpo.recipe import load, start_run
from mpo.run_folder import atomic_path, is_done, mark_done, mark_failed, read_failed, write_json_atomic
from mpo.statistics import mean_se

from .recipe import BenchRecipe, dataset_seed, objective_folder, resolved

log = logging.getLogger("bench_mujoco.runner")


def load_recipe(path, overrides=()) -> BenchRecipe:
    """Read, override and validate a ``kind: mujoco`` recipe file (``mpo.recipe.load``)."""
    return load(path, list(overrides), kind="mujoco")


def build_datasets(r: BenchRecipe, task) -> dict:
    """{pool: folder} for the recipe's settings, generated or found in the cache (base and noisy
    settings share the base pool)."""
    from . import dataset as ds

    settings = list(r.settings)
    return {pool: ds.build_pool(r.dataset.cache_dir, task, r.agents.good, r.agents.bad, pool, r.dataset.rows,
                                r.dataset.trajectory_length, dataset_seed(r), [s for s in settings if s.pool == pool],
                                r.dataset.judge_temperature, nthread=r.nthread)
            for pool in dict.fromkeys(s.pool for s in settings)}


def _agent_scores(returns: np.ndarray) -> dict:
    """Per-agent mean over episodes, then mean and standard error over agents."""
    per_agent = returns.mean(1)
    mean, se = mean_se(per_agent)
    return {"mean": mean, "se": se, "n_agents": int(per_agent.size), "episodes": int(returns.shape[1]),
            "per_agent": per_agent.tolist()}


def run(recipe: BenchRecipe | str | os.PathLike, overrides=(), source: str | None = None) -> Path:
    """Run the comparison ``recipe`` describes; returns the run folder."""
    if not isinstance(recipe, BenchRecipe):
        source = source or str(recipe)
        recipe = load_recipe(recipe, overrides)
    r = resolved(recipe, source)
    folder, started = start_run(r, "bench-run", source)
    run_dir = folder.path
    if not started:
        return run_dir

    # Validated; from here on jax and mujoco load.
    from tqdm import tqdm

    from . import dataset as ds, offline
    from .evaluate import evaluate_agents
    from .report import write_report
    from .tasks import get_task

    task = get_task(r.task, **r.task_params)
    timing = {"datasets_s": 0.0, "train_s": 0.0, "eval_s": 0.0}

    good, bad = ds.load_agent(r.agents.good), ds.load_agent(r.agents.bad)
    config = bad[1]
    for key, (_, cfg, _) in (("good", good), ("bad", bad)):
        if (cfg.obs_size, cfg.action_size) != (task.obs_size, task.action_size):
            raise ConfigError(f"{source}: agents.{key}: its policy takes {cfg.obs_size} observations and gives "
                              f"{cfg.action_size} actions; task {task.name!r} has {task.obs_size} and {task.action_size}")
    if good[1] != bad[1]:
        raise ConfigError(f"{source}: agents: good and bad have different policy networks ({good[1]} vs {bad[1]}); "
                          "offline training starts from one network shape")

    # 1. Datasets: one trajectory pool per pool kind (base settings share one), labels per setting.
    t0 = time.time()
    settings = list(r.settings)
    pools = build_datasets(r, task)
    timing["datasets_s"] = round(time.time() - t0, 1)
    write_json_atomic(run_dir / "datasets.json", {
        s.name: {"folder": str(pools[s.pool]), "labels": ds.labels_name(s, r.dataset.judge_temperature),
                 **json.loads((pools[s.pool] / "dataset.json").read_text())["labels"][ds.labels_name(s, r.dataset.judge_temperature)]}
        for s in settings})

    # 2. The dataset's two agents on the evaluation starts (the table's reference rows).
    ev = r.evaluation
    eval_seed = r.seed + 1000  # evaluation starts differ from the dataset's
    agents_file = run_dir / "agents.json"
    if ev.reference_agents and not agents_file.exists():
        t0 = time.time()
        stacked = {k: np.stack([good[0][k], bad[0][k]]) for k in good[0]}
        res = evaluate_agents(stacked, config, task, ev.episodes, eval_seed, ev.engine, ev.deterministic,
                              ev.episode_length, r.nthread)
        doc = {name: {"folder": folder, "label": man.get("label"), **_episode_stats(res["return"][i]),
                      "mean_length": float(res["length"][i].mean())}
               for i, (name, folder, man) in enumerate((("good", r.agents.good, good[2]), ("bad", r.agents.bad, bad[2])))}
        write_json_atomic(agents_file, doc)
        timing["eval_s"] += time.time() - t0

    # 3. Every cell: train the agents together, evaluate them, write the cell's files.
    cells = r.cells(source or "<recipe>")  # the plan validation built: each cell's stages, objectives built once
    # one compiled program for every pair objective of the run (a lax.switch picks the cell's own)
    program = offline.one_program(st.objective for c in cells for st in c.stages)
    shared = SharedStages({SharedStages.key(c.setting.name, c.stages[0]) for c in cells if len(c.stages) > 1} - {None})
    bar = tqdm(total=len(cells), unit="cell", desc=f"bench {r.name}", mininterval=1)
    results, diverged = [], []
    trained_agents = 0
    for s, i, spec, plan, _ in cells:
        cdir = run_dir / "cells" / s.name / objective_folder(spec.label)
        bar.set_postfix_str(f"{s.name} / {spec.label}")
        if is_done(cdir):
            results.append(json.loads((cdir / "returns.json").read_text()))
            bar.update(1)
            continue
        if read_failed(cdir) is not None:  # diverged in an earlier session: a result, not retrained
            diverged.append(_diverged_row(run_dir, cdir, s.name, spec.label, read_failed(cdir)["reason"]))
            bar.update(1)
            continue
        t0 = time.time()
        pool = ds.read_pool(pools[s.pool])
        data = ds.preference_arrays(pool, ds.read_labels(pools[s.pool], s, r.dataset.judge_temperature))
        if r.training.init == "bad":
            init = offline.initial_params(config, r.training.agents, bad[0], r.seed)
        else:
            norm = offline.dataset_normalizer(pool["obs"], pool["length"])
            init = offline.initial_params(config, r.training.agents, "random", r.seed, normalizer=norm)
        stages = [offline.Stage(obj, ep, f"{j}-{obj.name}", lr, program_objectives=program)
                  for j, (obj, ep, lr) in enumerate(plan)]
        optimizer = offline.OptimizerSettings(r.training.minibatch_size, r.training.learning_rate, r.training.max_grad_norm)
        ebar = tqdm(total=sum(st.epochs for st in stages), unit="epoch", leave=False, position=1,
                    desc=f"  {r.training.agents} agents")
        start = shared.get(SharedStages.key(s.name, stages[0])) if len(stages) > 1 else None
        try:
            if start is None:
                params, metrics = offline.train_agents(
                    data, stages, config, init, optimizer, seed=r.seed, progress_fn=lambda n: ebar.update(n - ebar.n),
                    where=f"{source or r.name}: cell {s.name} / {spec.label}",
                    on_epoch=shared.recorder(s.name, stages[0], spec.label))
            else:  # the first stage was trained by an earlier cell: continue from its state
                ebar.update(stages[0].epochs)
                params, metrics = offline.train_agents(
                    data, stages[1:], config, start["params"], optimizer, keys=start["keys"],
                    progress_fn=lambda n: ebar.update(stages[0].epochs + n - ebar.n),
                    where=f"{source or r.name}: cell {s.name} / {spec.label}")
                metrics["stages"].insert(0, {**start["history"], "shared_with": start["cell"]})
        except offline.NonFiniteLoss as e:
            cdir.mkdir(parents=True, exist_ok=True)
            mark_failed(cdir, str(e), train_s=round(time.time() - t0, 2))
            diverged.append(_diverged_row(run_dir, cdir, s.name, spec.label, str(e)))
            log.warning("%s / %s diverged (recorded; the other cells go on): %s", s.name, spec.label, e)
            bar.update(1)
            continue
        finally:
            ebar.close()
        dt_train = time.time() - t0
        t1 = time.time()
        res = evaluate_agents(params, config, task, ev.episodes, eval_seed, ev.engine, ev.deterministic,
                              ev.episode_length, r.nthread)
        dt_eval = time.time() - t1
        cdir.mkdir(parents=True, exist_ok=True)
        _save_stack(cdir / "params.safetensors", params, config)
        write_json_atomic(cdir / "metrics.json", {**metrics, "train_s": round(dt_train, 2)})
        row = {"setting": s.name, "objective": spec.label, "objective_spec": r.objectives[i].name or r.objectives[i].file,
               "stages": [{"objective": st.objective.to_dict(), "epochs": st.epochs, "learning_rate": st.learning_rate}
                          for st in stages],
               **_agent_scores(res["return"]), "returns": res["return"].tolist(),
               "lengths": res["length"].tolist(), "train_s": round(dt_train, 2), "eval_s": round(dt_eval, 2)}
        write_json_atomic(cdir / "returns.json", row)
        mark_done(cdir, train_s=row["train_s"], eval_s=row["eval_s"])
        results.append(row)
        trained_agents += r.training.agents
        timing["train_s"] += dt_train
        timing["eval_s"] += dt_eval
        log.info("%s / %s: %.0f +- %s over %d agents (train %.0f s, eval %.0f s)", s.name, spec.label, row["mean"],
                 "n/a" if row["se"] is None else f"{row['se']:.0f}", row["n_agents"], dt_train, dt_eval)
        bar.update(1)
    bar.close()

    # 4. Results, table, plot; DONE last.
    agents = json.loads(agents_file.read_text()) if agents_file.exists() else {}
    if trained_agents and timing["train_s"] > 0:  # cells trained in this session (resumed ones are read back)
        timing["agents_trained_per_minute"] = trained_agents / (timing["train_s"] / 60.0)
    timing = {k: round(v, 2) for k, v in timing.items()}
    write_json_atomic(run_dir / "results.json", {"task": r.task, "settings": [s.name for s in settings],
                                                 "objectives": [o.label for o in r.objectives], "cells": results,
                                                 "diverged": diverged, "agents": agents,
                                                 "timing_this_session": timing})
    write_report(run_dir, r, results, agents, diverged)
    folder.finish(cells=len(results), diverged=len(diverged), timing_this_session=timing)
    return run_dir


class SharedStages:
    """First stages that several cells of a setting share (the 10 SFT epochs before DPO, IPO and SimPO,
    which are also the SFT cell's first 10 epochs): the first cell to train one keeps its agents'
    parameters and keys after those epochs; later cells start there and train only their own stages,
    exactly as if they had trained the shared stage themselves (same start, seed and data)."""

    def __init__(self, wanted: set):
        self.wanted = wanted  # {key(...)} of the first stages later cells start from
        self.states: dict = {}

    @staticmethod
    def key(setting: str, stage) -> tuple | None:
        """What the state after ``stage`` (an ``(objective, epochs, learning rate)`` plan entry or an
        ``offline.Stage``) depends on besides the start, seed and data every cell of a run shares.
        None for objectives that read the training progress: their path depends on the plan's length."""
        objective, epochs, lr = (stage if isinstance(stage, tuple)
                                 else (stage.objective, stage.epochs, stage.learning_rate))
        if objective.needs_progress:
            return None
        from .offline import objective_key

        return (setting, objective_key(objective), float(lr), int(epochs))

    def get(self, key):
        return None if key is None else self.states.get(key)

    def recorder(self, setting: str, stage, cell: str):
        """``on_epoch`` for ``offline.train_agents``: keeps the state after each wanted epoch count of
        ``stage`` (the cell's first)."""

        def on_epoch(stage_index, epoch, params, keys, rows):
            if stage_index != 0 or stage.objective.needs_progress:
                return
            key = SharedStages.key(setting, (stage.objective, epoch + 1, stage.learning_rate))
            if key in self.wanted and key not in self.states:
                history = {"stage": f"0-{stage.objective.name}", "objective": stage.objective.to_dict(),
                           "epochs": epoch + 1, "learning_rate": stage.learning_rate, "per_epoch": list(rows)}
                self.states[key] = {"params": {k: np.asarray(v) for k, v in params.items()}, "keys": np.asarray(keys),
                                    "history": history, "cell": cell}

        return on_epoch


def _diverged_row(run_dir: Path, cdir: Path, setting: str, objective: str, reason: str) -> dict:
    return {"setting": setting, "objective": objective, "cell": str(cdir.relative_to(run_dir)), "reason": reason}


def _episode_stats(returns: np.ndarray) -> dict:
    mean, se = mean_se(np.asarray(returns, np.float64))
    return {"mean": mean, "se": se, "episodes": int(np.size(returns))}


def _save_stack(path: Path, params, config):
    from safetensors.numpy import save_file

    meta = {"format": "mpo-bench-policy-stack/1", "config": json.dumps(config.to_dict()),
            "agents": str(next(iter(params.values())).shape[0])}
    with atomic_path(path) as tmp:
        save_file({k: np.ascontiguousarray(v, np.float32) for k, v in params.items()}, str(tmp), metadata=meta)
