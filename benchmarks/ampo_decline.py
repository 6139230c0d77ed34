"""How much an AMPO run folder's rows decline after their best, per row, and what the declining seeds
look like (issue 28). Reads what ``mpo rl`` wrote (``curves/<env>/<row>.json``); trains nothing.

    mpo rl recipes/rl/ampo_decline_cpu.yaml
    python benchmarks/ampo_decline.py runs/rl/ampo_decline_cpu [MORE_RUN_DIRS] [--threshold 300] [--drop 100]

Per (environment, row) it prints:

- ``final``: the mean over the last ``final_fraction`` of updates per seed, mean ± standard error over
  seeds, and the median seed; ``best``: the best window of that length on the seed-averaged curve;
  ``gap``: best - final, and whether it is within two standard errors of the final (the issue's goal);
- ``declining``: seeds whose own best window is more than ``--drop`` above their final; ``below``: seeds
  whose final is under ``--threshold`` (default 300 on CartPole, -200 on Acrobot);
- the diagnostics the loop logs, at the end against at the run's best window: the actor's output on
  the taken actions |f^t(a)| and the policy's entropy, for the declining seeds and the others;
- ``logged``: the same final on the thesis's public code's curve (every environment's last finished
  episode at every step, averaged: longer episodes weigh more).

Several run folders are read as one table (their rows in order). Writes ``decline_<env>.png`` into
the first run folder: per row, the mean curve of the declining seeds and
of the others, and |f^t(a)| over training.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

THRESHOLDS = {"CartPole-v1": 300.0, "Acrobot-v1": -200.0}


def windows(curves: np.ndarray, k: int) -> np.ndarray:
    """(seeds, updates - k + 1): the NaN-aware mean of every window of k updates, per seed."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a window in which no episode ended
        return np.stack([np.nanmean(curves[:, i:i + k], axis=1) for i in range(curves.shape[1] - k + 1)], axis=1)


def row_stats(x: dict, fraction: float, threshold: float, drop: float) -> dict:
    from mpo.statistics import mean_se

    ret = np.asarray(x["episode_return"], dtype=float)
    k = max(1, int(math.ceil(fraction * ret.shape[1])))
    per_seed = windows(ret, k)
    final = per_seed[:, -1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean_curve = np.nanmean(ret, axis=0)
    best_at = int(np.nanargmax(windows(mean_curve[None], k)[0]))
    best = float(windows(mean_curve[None], k)[0, best_at])
    mean, se = mean_se(final)
    declining = np.nanmax(per_seed, axis=1) - final > drop
    out = {"row": x["row"], "seeds": len(final), "final": mean, "se": se, "median": float(np.nanmedian(final)),
           "best": best, "gap": best - mean, "within_2se": bool(best - mean <= 2 * (se or 0.0)),
           "declining": int(declining.sum()), "below": int((final < threshold).sum()), "k": k, "best_at": best_at,
           "declining_mask": declining.tolist()}
    for name in ("f_taken_abs", "entropy"):
        if name not in x:
            continue
        v = np.asarray(x[name], dtype=float)
        end, at_best = v[:, -k:].mean(axis=1), v[:, best_at:best_at + k].mean(axis=1)
        for group, mask in (("declining", declining), ("others", ~declining)):
            out[f"{name}_{group}"] = (float(at_best[mask].mean()), float(end[mask].mean())) if mask.any() else None
    if "logged_return" in x:
        logged = np.asarray(x["logged_return"], dtype=float)
        out["logged_final"] = mean_se(logged[:, -k:].mean(axis=1))
    return out


def fmt_pair(p) -> str:
    return "-" if p is None else f"{p[0]:.3g} -> {p[1]:.3g}"


def rows_of(run_dir: Path) -> tuple[float, dict[str, list[dict]]]:
    """(final_fraction, {env: [row results in the recipe's order]}) of one run folder."""
    import yaml

    recipe = yaml.safe_load((run_dir / "resolved_recipe.yaml").read_text())
    out = {}
    for env_dir in sorted((run_dir / "curves").iterdir()):
        out[env_dir.name] = [json.loads((env_dir / f"{r['name']}.json").read_text()) for r in recipe["ampo"]["rows"]
                             if (env_dir / f"{r['name']}.json").exists()]
    return recipe["ampo"]["final_fraction"], out


def report(run_dirs: list[Path], threshold: float | None, drop: float) -> str:
    by_env: dict[str, list[dict]] = {}
    fractions = set()
    for d in run_dirs:
        fraction, rows = rows_of(d)
        fractions.add(fraction)
        for env, xs in rows.items():
            by_env.setdefault(env, []).extend(xs)
    if len(fractions) > 1:
        raise SystemExit(f"the run folders' final_fraction differ ({sorted(fractions)}): not one table")
    fraction = fractions.pop()
    lines = []
    for env, rows in by_env.items():
        thr = threshold if threshold is not None else THRESHOLDS.get(env, -math.inf)
        stats = [row_stats(x, fraction, thr, drop) for x in rows]
        lines += [f"**{env}** ({', '.join(d.name for d in run_dirs)}): final over the last {fraction:.0%} of updates; "
                  f"declining = a seed's best window more than {drop:g} above its final; below = final under {thr:g}; "
                  f"|f(a)| and entropy at the best window -> at the end", "",
                  "| row | seeds | final ± SE | median | best | gap | within 2 SE | declining | below | "
                  "|f(a)|, declining | |f(a)|, others | entropy, declining | entropy, others | public code's curve |",
                  "|---|---:|---:|---:|---:|---:|:---:|---:|---:|---:|---:|---:|---:|---:|"]
        for s in stats:
            logged = s.get("logged_final")
            lines.append(f"| {s['row']} | {s['seeds']} | {s['final']:.1f} ± {s['se'] or 0:.1f} | {s['median']:.1f} | "
                         f"{s['best']:.1f} | {s['gap']:.1f} | {'yes' if s['within_2se'] else 'no'} | {s['declining']} | "
                         f"{s['below']} | {fmt_pair(s.get('f_taken_abs_declining'))} | {fmt_pair(s.get('f_taken_abs_others'))} | "
                         f"{fmt_pair(s.get('entropy_declining'))} | {fmt_pair(s.get('entropy_others'))} | "
                         + ("-" if logged is None else f"{logged[0]:.1f} ± {logged[1] or 0:.1f}") + " |")
        lines.append("")
        plot(run_dirs[0], env, rows, stats)
    return "\n".join(lines)


def plot(run_dir: Path, env: str, rows: list[dict], stats: list[dict]) -> None:
    from mpo.plots import pyplot, save

    plt = pyplot()
    if plt is None:
        return
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    for x, s in zip(rows, stats):
        ret = np.asarray(x["episode_return"], dtype=float)
        steps = np.arange(1, ret.shape[1] + 1) * x["env_steps_per_seed"] / ret.shape[1]
        mask = np.asarray(s["declining_mask"])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            (line,) = ax.plot(steps, np.nanmean(ret[~mask], axis=0), lw=1, label=f"{x['row']}: {int((~mask).sum())} others")
            if mask.any():
                ax.plot(steps, np.nanmean(ret[mask], axis=0), lw=1, ls="--", color=line.get_color(),
                        label=f"{x['row']}: {int(mask.sum())} declining")
        if "f_taken_abs" in x:
            bx.semilogy(steps, np.asarray(x["f_taken_abs"], dtype=float).mean(axis=0), lw=1, color=line.get_color(),
                        label=x["row"])
    ax.set(xlabel="environment steps", ylabel="episode return", title=f"{env}: declining seeds (dashed) and the others")
    bx.set(xlabel="environment steps", ylabel="|f(a)| on the taken actions", title="the actor's output scale")
    ax.legend(fontsize=6)
    bx.legend(fontsize=6)
    save(fig, run_dir / f"decline_{env}.png")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run_dirs", type=Path, nargs="+", help="run folders of mpo rl (method: ampo), read as one table")
    p.add_argument("--threshold", type=float, default=None, help="a seed's final below this counts (default by env)")
    p.add_argument("--drop", type=float, default=100.0, help="a seed declines if its best window beats its final by more")
    a = p.parse_args(argv)
    print(report(a.run_dirs, a.threshold, a.drop))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
