"""``mpo rl RECIPE`` for ``method: ampo``: chapter 3's Figure 1 (AMPO with several mirror maps against
PPO on gymnax environments), one file per (environment, row) in the run folder.

Run folder (``output_dir``, default runs/rl/<name>):
    resolved_recipe.yaml, run.json        the recipe as run; versions, seed, machine
    curves/<env>/<row>.json               per seed and update: mean return of the episodes that ended;
                                          the config, seconds, env steps per second, the final return
    figure1_<env>.png                     mean ± standard error over seeds against env steps, per row
    table.md                              final return (mean over the last ``final_fraction`` of updates,
                                          ± standard error over seeds), the best window of that length,
                                          seconds and env steps/s per row
    DONE                                  written last

Each (environment, row) is one compiled program vmapped over the recipe's seeds
(``mpo.rl.ampo.run_seeds``); a rerun skips the pairs whose file exists (resume).
"""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path

from mpo.provenance import run_info
from mpo.recipe import start_run
from mpo.run_folder import RunFolder, json_safe, write_text_atomic
from mpo.statistics import mean_se

from .recipe import RLRecipe, resolved


DIAGNOSTICS = ("f_taken_abs", "entropy", "logged_return", "taken_probability", "actor_loss", "value_loss")


def config_of(recipe: RLRecipe, env: str, row):
    from .ampo import AMPOConfig

    a = recipe.ampo
    return AMPOConfig(env=env, loss=row.loss, mirror_map=row.mirror_map, eta=row.eta, eta_growth=row.eta_growth,
                      **{**a.settings, **row.settings})


def run_pair(recipe: RLRecipe, env: str, row, seed: int) -> dict:
    """All seeds of one (environment, row): curves, final return, wall time and throughput."""
    import numpy as np
    from tqdm import tqdm

    from .ampo import final_returns, run_seeds

    cfg = config_of(recipe, env, row)
    start = time.perf_counter()
    with tqdm(total=cfg.num_updates, desc=f"  {env} / {row.name}, {recipe.ampo.seeds} seeds", unit="update",
              leave=False) as bar:
        curves = run_seeds(cfg, recipe.ampo.seeds, seed, on_update=lambda t: bar.update(1))
    seconds = time.perf_counter() - start
    ret = np.asarray(curves["episode_return"])
    per_seed = final_returns(curves, recipe.ampo.final_fraction)
    mean, se = mean_se(per_seed)
    steps = cfg.num_updates * cfg.num_envs * cfg.num_steps
    return {"env": env, "row": row.name, "loss": row.loss, "mirror_map": row.mirror_map, "eta": row.eta,
            "eta_growth": row.eta_growth, "seeds": recipe.ampo.seeds, "config": json_safe(vars(cfg)),
            "env_steps_per_seed": steps, "seconds": seconds, "env_steps_per_second": steps * recipe.ampo.seeds / seconds,
            "final_return": mean, "final_return_se": se, "final_return_per_seed": per_seed.tolist(),
            "final_updates": max(1, int(math.ceil(recipe.ampo.final_fraction * ret.shape[1]))),
            "episode_return": ret.tolist(), "episodes": np.asarray(curves["episodes"]).tolist(),
            # per seed and update, to read a decline by: the actor's scale, the policy's entropy, the
            # public code's time-weighted curve
            **{k: np.asarray(curves[k]).tolist() for k in DIAGNOSTICS if k in curves}}


def run(recipe: RLRecipe, source: str | None = None) -> Path:
    r = resolved(recipe)
    folder, started = start_run(r, "rl-ampo", source)
    if not started:
        return folder.path
    results = evaluate(folder, r, r.ampo.envs, r.ampo.rows, r.seed)
    write_text_atomic(folder.path / "table.md", table(r, results))
    plot_curves(folder.path, r, results)
    folder.write_json("run.json", run_info(kind="rl-ampo", recipe=source, seed=r.seed, status="done"))
    folder.finish(pairs=len(results))
    return folder.path


def evaluate(folder: RunFolder, r: RLRecipe, envs, rows, seed: int) -> list[dict]:
    """Every (environment, row), all seeds at once, one file each under curves/; files already there
    are read back (resume)."""
    from tqdm import tqdm

    pairs = [(env, row) for env in envs for row in rows]
    results = []
    bar = tqdm(pairs, desc="ampo: (env, row), all seeds at once", unit="run")
    for env, row in bar:
        bar.set_postfix_str(f"{env} / {row.name}")
        path = folder.path / "curves" / env / f"{row.name}.json"
        if not path.exists():
            folder.write_json(str(path.relative_to(folder.path)), json_safe(run_pair(r, env, row, seed)))
        results.append(json.loads(path.read_text()))
    bar.close()
    return results


def table(r: RLRecipe, results: list[dict]) -> str:
    envs = list(dict.fromkeys(x["env"] for x in results))
    rows = list(dict.fromkeys(x["row"] for x in results))
    cell = {(x["env"], x["row"]): x for x in results}
    lines = [f"**{r.name}: final return (mean of the last {r.ampo.final_fraction:.0%} of updates, mean ± standard "
             f"error over {r.ampo.seeds} seeds) and, in brackets, the best window of that length**", "",
             "| row | loss | mirror map | eta | " + " | ".join(envs) + " | seconds | env steps/s |",
             "|---|---|---|---:|" + "---:|" * len(envs) + "---:|---:|"]
    for name in rows:
        first = next(x for x in results if x["row"] == name)
        vals = []
        for env in envs:
            x = cell.get((env, name))
            vals.append("-" if x is None else f"{x['final_return']:.1f} ± {x['final_return_se'] or 0:.1f} "
                                              f"[{best_window(x, r.ampo.final_fraction):.1f}]")
        secs = sum(cell[(e, name)]["seconds"] for e in envs if (e, name) in cell)
        rate = sum(cell[(e, name)]["env_steps_per_second"] for e in envs if (e, name) in cell) / len(envs)
        mm = map_name(first["mirror_map"]) if first["loss"] == "ampo" else "(softmax)"
        eta = f"{first['eta']:g}" + (f" x {first['eta_growth']:g}^t" if first["eta_growth"] != 1 else "")
        lines.append(f"| {name} | {first['loss']} | {mm} | {eta} | " + " | ".join(vals) + f" | {secs:.0f} | {rate:.0f} |")
    steps = results[0]["env_steps_per_seed"]
    lines += ["", f"{steps} environment steps per seed; env steps/s counts every seed of a run (one vmapped program), "
                  f"averaged over the environments."]
    return "\n".join(lines) + "\n"


def best_window(result: dict, fraction: float) -> float:
    """The highest mean return over any window of ``fraction`` of the updates (seed-averaged curve):
    where a run peaked, beside where it ended."""
    import numpy as np

    ret = np.asarray(result["episode_return"], dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # updates in which no episode ended anywhere
        curve = np.nanmean(ret, axis=0)
    k = max(1, int(math.ceil(fraction * curve.size)))
    windows = [np.nanmean(curve[i:i + k]) for i in range(curve.size - k + 1)]
    return float(np.nanmax(windows))


def map_name(spec) -> str:
    """``tsallis(q=1.5)`` for {name: tsallis, q: 1.5}; ``phi_psi (CartPole-v1/map.json)`` for a map file;
    a name as it is."""
    if isinstance(spec, dict) and "file" in spec:
        f = Path(spec["file"])
        return f"phi_psi ({f.parent.name}/{f.name})"
    if isinstance(spec, dict):
        params = ", ".join(f"{k}={v:g}" if isinstance(v, (int, float)) else f"{k}={v}"
                           for k, v in spec.items() if k != "name")
        return f"{spec['name']}({params})" if params else str(spec["name"])
    return str(spec)


def plot_curves(run_dir: Path, r: RLRecipe, results: list[dict]) -> list[Path]:
    from mpo.plots import pyplot, save

    plt = pyplot()
    if plt is None:
        return []
    import numpy as np

    written = []
    for env in dict.fromkeys(x["env"] for x in results):
        fig, ax = plt.subplots(figsize=(6, 4))
        for x in (x for x in results if x["env"] == env):
            ret = np.asarray(x["episode_return"], dtype=float)
            mean, se = mean_se(ret, axis=0, omit_nan=True)  # NaN: updates in which no episode ended
            steps = np.arange(1, ret.shape[1] + 1) * x["env_steps_per_seed"] / ret.shape[1]
            (line,) = ax.plot(steps, mean, lw=1, label=x["row"])
            ax.fill_between(steps, mean - se, mean + se, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("episode return")
        ax.set_title(f"{env}: mean ± SE over {r.ampo.seeds} seeds")
        ax.legend(fontsize=7)
        written.append(save(fig, run_dir / f"figure1_{env}.png"))
    return written
