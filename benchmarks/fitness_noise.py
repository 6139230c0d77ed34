"""How noisy is a discovery search's fitness, and what buys signal: measured at the search's start
or, with ``--at FILE``, at a learned search's answer (does the signal the start shows persist along a
search?).

Through the code a search runs (``bench_mujoco.discover.prepare`` and ``train_members``), at the
start ``x0`` of a discovery recipe's space (or the answer's point) with its ``strategy.sigma``:

* ``K`` antithetic pairs ``x0 +- sigma eps_k`` (the directions an ES step compares), each trained
  ``S`` times ("repeats": a new shuffling key and new evaluation starts each time, as a new generation
  gets today), plus ``x0`` itself ``S`` times;
* every agent evaluated twice, on two independent sets of ``E`` episodes (common action noise within a
  set, as the search does), which separates the evaluation's noise from the training's.

Printed (one JSON line; ``--out`` also writes it):

* ``fixed``: one candidate's fitness spread across repeats (training shuffle + evaluation starts),
  split into the evaluation's part (from the two evaluations of the same agent) and the training's;
* ``pairs``: the antithetic difference ``d = F(+) - F(-)``: its noise variance (within a direction,
  across repeats) and its signal variance (between directions, minus the noise's share), and their
  ratio, the signal-to-noise ratio of one pair comparison (SNR), per evaluation set with its 95%
  interval and the p-value of no signal (few directions leave the interval wide); predicted for ``m`` agents per member
  and ``E'`` episodes from the two noise parts, and checked directly by averaging repeats;
* ``rank_agreement``: Spearman's correlation of the 2K members' fitnesses between two repeats (what a
  rank-shaped ES update sees), per-pair keys (today) against all members sharing one key (the
  ``fitness.common_seeds`` scheme; ``--schemes pair`` trains only the first, half the agents);
* seconds per agent trained and per episode evaluated, so each option's signal per second;
* ``pairs.repeat_agreement``: the ES gradient estimated once per repeat from the same K directions,
  the cosine between the estimates and the correlation of the differences between repeats (the SNR
  read a second way, with an interval that narrows with K: ``-K 64 -S 2`` measures it to about +-0.25);
  ``pairs.both_evaluation_sets`` gives both readings with each agent's two evaluations averaged;
* ``gradient_field_change``: how much a perturbation changes what the inner loop is told, the
  relative change |grad L(x0 + sigma eps) - grad L(x0)| / |grad L(x0)| of the objective's gradient in
  the training pairs' log-likelihoods under the start (``--gradient-only`` prints just this, in seconds).

    python benchmarks/fitness_noise.py --recipe recipes/discover/tla_noisy03_cpu.yaml
    python benchmarks/fitness_noise.py --recipe recipes/discover/tla_1s_learned_noisy03_cpu.yaml -K 6 -S 3
    python benchmarks/fitness_noise.py --recipe recipes/discover/tla_1s_learned_noisy03_cpu.yaml -K 6 -S 3 \
        --at recipes/discover/found/tla-1s-learned-noisy03-cpu.json

Arguments after the options are recipe overrides (``key.sub=value``).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def spearman(a, b) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def pair_snr(d: np.ndarray) -> dict:
    """d (K directions, S repeats): one-way ANOVA of the antithetic differences.

    With few directions the signal's estimate is coarse, so its 95% interval comes with it: under the
    random-effects model F = MS_between / MS_within is (1 + S snr) times an F(K - 1, K (S - 1)) variable,
    which gives the interval and the p-value of "no signal at all"."""
    from scipy import stats

    K, S = d.shape
    noise = float(np.mean(np.var(d, axis=1, ddof=1)))
    between = float(np.var(d.mean(1), ddof=1))
    signal = float(max(between - noise / S, 0.0))
    out = {"noise_var": noise, "signal_var": signal, "snr": signal / noise if noise > 0 else float("inf")}
    if noise > 0 and K > 1 and S > 1:
        F, df = S * between / noise, (K - 1, K * (S - 1))
        lo, hi = (max((F / stats.f.ppf(q, *df) - 1) / S, 0.0) for q in (0.975, 0.025))
        out |= {"F": F, "p_no_signal": float(stats.f.sf(F, *df)), "snr_95": [float(lo), float(hi)]}
    return out


def repeat_agreement(d: np.ndarray, eps: np.ndarray) -> dict:
    """d (K directions, S repeats), eps (K, dim): the ES gradient measured S times at one point.

    Each repeat's estimate is ``g_s = sum_k d_ks eps_k / K`` (the same directions, new keys and starts),
    so their cosine says whether one search step's direction would survive a second draw of the noise.
    The correlation of the K differences between repeats is the intra-class correlation, snr / (1 + snr),
    with a Fisher-z 95% interval: another reading of the SNR than the ANOVA's, and with many directions
    a narrow one."""
    K, S = d.shape
    pairs = [(s, t) for s in range(S) for t in range(s + 1, S)]
    g = d.T @ eps / K  # (S, dim)
    cos = [float(g[s] @ g[t] / (np.linalg.norm(g[s]) * np.linalg.norm(g[t]))) for s, t in pairs]
    r = float(np.mean([np.corrcoef(d[:, s], d[:, t])[0, 1] for s, t in pairs]))
    half = 1.96 / np.sqrt(max(K - 3, 1))
    lo, hi = (float(np.tanh(np.arctanh(np.clip(r, -0.999, 0.999)) + h)) for h in (-half, half))

    def snr(c):
        return max(c, 0.0) / (1 - c) if c < 1 else float("inf")

    return {"gradient_cosine": float(np.mean(cos)), "correlation": r, "correlation_95": [lo, hi],
            "snr": snr(r), "snr_95": [snr(lo), snr(hi)],
            # with no signal the estimates are independent draws in the span of the K directions
            "cosine_sd_no_signal": float(1 / np.sqrt(min(K, eps.shape[1])))}


def gradient_field_change(space, x0, sigma, logps, lengths, eps) -> list[float]:
    """Per direction: the relative change of d loss / d (lw, ll) over the training pairs (the field
    ``closest.json`` compares, ``bench_mujoco.found.gradient_field``)."""
    from bench_mujoco.found import gradient_field

    g0 = gradient_field(space.objective(x0), logps, lengths)
    return [float(np.linalg.norm(gradient_field(space.objective(x0 + sigma * e), logps, lengths) - g0) / np.linalg.norm(g0))
            for e in eps]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default=str(ROOT / "recipes" / "discover" / "tla_noisy03_cpu.yaml"))
    ap.add_argument("-K", "--directions", type=int, default=6, help="antithetic pairs")
    ap.add_argument("-S", "--repeats", type=int, default=3, help="trainings of each member (new keys and starts)")
    ap.add_argument("-E", "--episodes", type=int, default=None, help="episodes per evaluation (default: the recipe's)")
    ap.add_argument("--seed", type=int, default=12345, help="directions, keys and evaluation starts")
    ap.add_argument("--at", default=None, metavar="FILE",
                    help="measure at this answer of the recipe's (learned) space instead of its start")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    ap.add_argument("--gradient-only", action="store_true", help="only the gradient field's change (no training)")
    ap.add_argument("--schemes", default="pair,all",
                    help="key schemes to train: pair (a key per pair, the SNR's) and all (one key, the rank agreement's)")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    schemes = tuple(args.schemes.split(","))
    if schemes not in (("pair",), ("pair", "all")):
        ap.error("--schemes: 'pair' or 'pair,all' (the SNR is read from the pair scheme)")

    from bench_mujoco.xla_cpu import pin_xla_cpu

    pin_xla_cpu()
    import jax

    from bench_mujoco import discover
    from bench_mujoco.evaluate import evaluate_agents

    r = discover.resolved(discover.load_recipe(args.recipe, ["comparison=null", *args.overrides]), args.recipe)
    K, S, E = args.directions, args.repeats, args.episodes or r.fitness.episodes
    p = discover.prepare(r, args.recipe)
    x0, sigma = np.asarray(p.space.x0, np.float64), r.strategy.sigma
    if args.at:
        from bench_mujoco.found import answer_point
        from mpo.errors import MPOError

        try:
            x0 = np.asarray(answer_point(args.at, p.space)[1], np.float64)
        except MPOError as e:
            print(f"error: --at {e}", file=sys.stderr)
            return 2
    rng = np.random.default_rng(args.seed)
    eps = rng.standard_normal((K, x0.shape[0]))
    if p.space.kind == "learned" and p.space.base.needs_reference:
        field_change = None  # 2S: the gradient depends on the reference, not known before the SFT stage
    else:
        field_change = gradient_field_change(p.space, x0, sigma, np.asarray(p.start_logps, np.float64),
                                             np.stack([p.data["len_c"], p.data["len_r"]], 1), eps)
    if args.gradient_only:
        print(json.dumps({"recipe": args.recipe, "overrides": args.overrides, "at": args.at, "space": p.space.describe(),
                          "sigma": sigma, "gradient_field_change": field_change}))
        return 0
    members = np.concatenate([x0 + sigma * eps, x0 - sigma * eps, x0[None]]).astype(np.float32)  # (2K + 1, d)
    M = members.shape[0]

    def keys(n):
        k = jax.random.split(jax.random.key(int(rng.integers(2**31))), n)
        return np.asarray(jax.random.key_data(k), np.uint32)

    # Scheme "pair": pair k shares its key, pairs differ (today's); scheme "all": every member one key.
    pop, ks = [], []
    for scheme in schemes:
        for s in range(S):
            k = keys(K + 1)
            k_member = np.concatenate([k[:K], k[:K], k[K:]]) if scheme == "pair" else np.repeat(k[:1], M, 0)
            pop.append(members), ks.append(k_member)
    pop, ks = np.concatenate(pop), np.concatenate(ks)
    t0 = time.perf_counter()
    params, failed, _ = discover.train_members(r, p.space, p.data, p.config, p.start, pop, ks, "noise")
    train_s = time.perf_counter() - t0
    n_agents = pop.shape[0]
    f = r.fitness
    seeds = rng.integers(2**31 - 1, size=(2, 2 * S))  # drawn for both schemes, so one scheme meets the same starts
    returns = np.empty((2, n_agents, E))  # (evaluation set, agent, episode)
    t1 = time.perf_counter()
    for a in range(2):  # each repeat's agents meet their repeat's starts (as one generation's members do)
        for s in range(len(schemes) * S):
            sl = slice(s * M, (s + 1) * M)
            res = evaluate_agents({k: v[sl] for k, v in params.items()}, p.config, p.task, E, int(seeds[a, s]),
                                  f.engine, f.deterministic, f.episode_length, r.nthread, common_noise=True)
            returns[a, sl] = res["return"]
    eval_s = time.perf_counter() - t1
    fit = returns.mean(2).reshape(2, len(schemes), S, M)  # (evaluation set, scheme, repeat, member)
    if failed:
        print(f"diverged agents: {failed}", file=sys.stderr)

    # One candidate (x0): spread across repeats, and the evaluation's part of it.
    x0_fit = fit[:, 0, :, -1]  # (2, S)
    eval_var = float(np.mean((x0_fit[0] - x0_fit[1]) ** 2) / 2)  # var of one E-episode evaluation
    total_var = float(np.var(x0_fit[0], ddof=1))
    per_episode_sd = float(np.mean(np.std(returns[:, :, :], axis=2, ddof=1)))
    # The pair differences, per evaluation set; their noise split the same way.
    d = fit[:, 0, :, :K] - fit[:, 0, :, K : 2 * K]  # (2, S, K)
    snr = [pair_snr(d[a].T) for a in range(2)]
    noise = float(np.mean([s["noise_var"] for s in snr]))
    signal = float(np.mean([s["signal_var"] for s in snr]))
    d_eval = float(np.mean((d[0] - d[1]) ** 2) / 2)  # the evaluation's share of the difference's variance
    d_train = max(noise - d_eval, 0.0)
    train_per_agent = train_s / n_agents
    eval_per_episode = eval_s / (2 * n_agents * E)

    def predicted(m, e):
        n = (d_train + d_eval * E / e) / m
        cost = m * (train_per_agent + e * eval_per_episode)
        return {"agents": m, "episodes": e, "snr": signal / n if n > 0 else None, "seconds_per_member": round(cost, 2),
                "snr_per_second": (signal / n) / cost if n > 0 else None}

    agreement = [repeat_agreement(d[a].T, eps) for a in range(2)] if S >= 2 else None
    both = d.mean(0).T  # (K, S): each difference over both evaluation sets, 2E episodes
    both_sets = {"snr": pair_snr(both), "repeat_agreement": repeat_agreement(both, eps) if S >= 2 else None}
    # Checked directly: m agents per member = the mean over m repeats (disjoint groups; needs S >= 2m).
    direct = {m: pair_snr(np.stack([d[0, i * m : (i + 1) * m].mean(0) for i in range(S // m)]).T)["snr"]
              for m in range(1, S // 2 + 1)}
    rank = {scheme: float(np.mean([spearman(fit[0, i, s, :2 * K], fit[0, i, t, :2 * K])
                                   for s in range(S) for t in range(s + 1, S)]))
            for i, scheme in enumerate(schemes)}
    out = {
        "recipe": args.recipe, "overrides": args.overrides, "at": args.at, "space": p.space.describe(), "dim": int(x0.shape[0]),
        "sigma": sigma, "directions": K, "repeats": S, "episodes": E, "agents_trained": n_agents,
        "fixed": {"mean": float(x0_fit.mean()), "sd_total": total_var**0.5, "sd_evaluation": eval_var**0.5,
                  "sd_training": max(total_var - eval_var, 0.0) ** 0.5, "sd_per_episode": per_episode_sd},
        "pairs": {"mean_abs_d": float(np.mean(np.abs(d))), "signal_sd": signal**0.5, "noise_sd": noise**0.5,
                  "per_evaluation_set": snr,
                  "noise_sd_evaluation": d_eval**0.5, "noise_sd_training": d_train**0.5,
                  "snr": signal / noise if noise > 0 else None,
                  "predicted": [predicted(m, e) for m in (1, 2, 4) for e in sorted({E // 2 or 1, E, 2 * E, 5 * E})],
                  "direct_mean_of_repeats": direct,
                  # per evaluation set: the gradient estimated S times at x0 (repeat_agreement)
                  "repeat_agreement": agreement,
                  # the same with each agent's two evaluations averaged (2E episodes): the sharpest reading
                  "both_evaluation_sets": both_sets},
        "rank_agreement": rank, "gradient_field_change": field_change,
        "train_s_per_agent": round(train_per_agent, 3), "eval_s_per_episode": round(eval_per_episode, 4),
        "train_s": round(train_s, 1), "eval_s": round(eval_s, 1), "diverged": failed,
        "host": platform.node(), "processor": platform.processor() or platform.machine(),
        # the raw fitnesses, (evaluation set, key scheme, repeat, member: +eps_1..K, -eps_1..K, x0)
        "fitness": np.round(fit, 2).tolist(),
    }
    text = json.dumps(out)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
