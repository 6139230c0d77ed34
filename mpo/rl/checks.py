"""Chapter 2's claims, measured. Each check is a function of a network and settings that returns plain
data (JSON-ready); ``mpo.rl.dnpg_run`` writes it, tabulates it and plots it.

    decay(...)         Proposition 4.6: max |Q_k(s,a) - Q_k(s~,a~)| and |V_k(s) - V_k(s~)| over pairs equal on
                       N^r_k, against c psi^{r+1} and c' phi^{r+1} (exact, small K)
    gap(...)           Theorem 5.1: V*(mu) - V^{pi_t}(mu) of Algorithm 1 for each radius r, exact and sampled
                       advantages, against the localization term (c psi^{r+1} + c' phi^{r+1}) / (1 - gamma)
    scaling(...)       the cost of one iteration against K: Algorithm 1 with the sampler (flat per agent) beside
                       centralized NPG (exact: exponential in K; sampled at the sample size that gives it
                       Corollary 5.2's statistical error of the decentralized run: polynomial in K)
    independence(...)  Remark 3.1: with kappa = 0 and r = 0, Algorithm 1 on K agents equals K single-agent NPG runs
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from . import dnpg
from .networked import Graph, GlobalModel, NetworkedMDP, decay_bound, measured_decay, ring

Progress = Callable[[int], None] | None  # progress_fn(n): n more iterations done (a tqdm bar's update)


def _policy_tv(model: GlobalModel, pc: dnpg.PolicyClass, theta: np.ndarray, r: int) -> float:
    """sup over agents and state pairs equal on N^r_k of TV(pi_k(.|s), pi_k(.|s~)) (Assumption 4.2's left side)."""
    mdp = model.mdp
    k, ns = mdp.n_agents, mdp.n_states
    probs = dnpg.softmax(dnpg.local_logits(pc, theta, dnpg.positions(pc, model.states)))  # (S, K, nA)
    worst = 0.0
    for agent in range(k):
        outside = tuple(np.flatnonzero(mdp.graph.distances[agent] > r))
        if not outside:
            continue
        p = probs[:, agent].reshape((ns,) * k + (mdp.n_actions,))
        # TV = 1/2 sum_a |p - p~|; its sup over pairs is at most 1/2 sum_a (max - min) and, with 2 actions, equal
        spread = p.max(axis=outside) - p.min(axis=outside)
        worst = max(worst, float(0.5 * spread.sum(-1).max()))
    return worst


def policy_xi(model: GlobalModel, pc: dnpg.PolicyClass, theta: np.ndarray, beta: float) -> float:
    """The smallest xi with sup TV <= xi e^{-beta r} for every r (Assumption 4.2) for this policy; an upper
    bound of it when n_actions > 2 (see ``_policy_tv``). Zero for r >= the policy's radius."""
    return max([_policy_tv(model, pc, theta, r) * math.exp(beta * r) for r in range(pc.radius)] or [0.0])


def run_exact(model: GlobalModel, pc: dnpg.PolicyClass, iterations: int, eta: float, w_radius: float,
              centralized: bool = False, progress_fn: Progress = None) -> tuple[np.ndarray, list[dict]]:
    """Algorithm 1 (or centralized NPG) with exact advantages from theta = 0; the value before each step."""
    theta = dnpg.uniform_parameters(model.mdp, pc)
    curve = []
    for t in range(iterations):
        theta, m = dnpg.exact_iteration(model, pc, theta, eta, w_radius, centralized)
        curve.append({"iteration": t, **m})
        if progress_fn:
            progress_fn(1)
    curve.append({"iteration": iterations, "value": dnpg.exact_value(model, pc, theta)})
    return theta, curve


def run_sampled(mdp: NetworkedMDP, pc: dnpg.PolicyClass, iterations: int, eta: float, w_radius: float,
                samples: int, seed: int, sgd_step: float | None = None, centralized: bool = False,
                value_of: Callable[[np.ndarray], float] | None = None,
                progress_fn: Progress = None) -> tuple[np.ndarray, list[dict], dict]:
    """Algorithm 1 with Algorithm 2's sampler from theta = 0. ``value_of(theta)`` (e.g. the exact value on a
    small network) is recorded before each step and at the end. Returns theta, the curve and timings."""
    import jax

    step = dnpg.make_sampled_iteration(mdp, pc, samples, eta, w_radius, sgd_step, centralized)
    theta = jax.numpy.asarray(dnpg.uniform_parameters(mdp, pc), jax.numpy.float32)
    key = jax.random.key(seed)
    curve, times = [], []
    for t in range(iterations):
        key, sub = jax.random.split(key)
        row = {"iteration": t}
        if value_of is not None:
            row["value"] = value_of(np.asarray(theta, np.float64))
        t0 = time.perf_counter()
        theta, m = step(sub, theta)
        theta.block_until_ready()
        times.append(time.perf_counter() - t0)
        curve.append({**row, **{k: float(v) for k, v in m.items()}})
        if progress_fn:
            progress_fn(1)
    if value_of is not None:
        curve.append({"iteration": iterations, "value": value_of(np.asarray(theta, np.float64))})
    timing = {"first_s": times[0] if times else None,  # includes compilation
              "per_iteration_s": float(np.median(times[1:])) if len(times) > 1 else None,
              "sgd_step": step.sgd_step}
    return np.asarray(theta, np.float64), curve, timing


# -- Proposition 4.6 ------------------------------------------------------------------------------------


def decay(mdp: NetworkedMDP, radii, policies: dict[str, tuple[dnpg.PolicyClass, np.ndarray]]) -> dict:
    """Measured Q and V decay with r for each named policy, beside Proposition 4.6's bounds (the best beta
    for each r; the V bound uses the policy's own xi at that beta)."""
    model = GlobalModel(mdp)
    out = {"radius": list(radii), "q_bound": [], "q_bound_beta": [], "policies": {}}
    for r in radii:
        b, beta = decay_bound(mdp, r)
        out["q_bound"].append(b)
        out["q_bound_beta"].append(beta)
    for name, (pc, theta) in policies.items():
        probs = dnpg.softmax(dnpg.local_logits(pc, theta, dnpg.positions(pc, model.states)))
        m = measured_decay(model, model.evaluate(model.joint_policy(probs)), radii)
        v_bound = []
        for r in radii:
            # the V bound at the beta that is best for this r, with this policy's xi at that beta
            best = math.inf
            for beta in np.linspace(0.0, 6.0, 121):
                best = min(best, decay_bound(mdp, r, xi=policy_xi(model, pc, theta, float(beta)), which="v",
                                             betas=[float(beta)])[0])
            v_bound.append(best)
        out["policies"][name] = {"policy_radius": pc.radius, "q": m["q"], "v": m["v"], "v_bound": v_bound,
                                 "q_within_bound": all(q <= b * (1 + 1e-9) for q, b in zip(m["q"], out["q_bound"])),
                                 "v_within_bound": all(v <= b * (1 + 1e-9) for v, b in zip(m["v"], v_bound)),
                                 "q_decay_per_hop": _rate(m["q"])}
    return out


def _rate(x: list[float]) -> float | None:
    """Geometric mean of x[r+1] / x[r] over the radii where both are above 1e-12 (the measured psi)."""
    pairs = [(a, b) for a, b in zip(x, x[1:]) if a > 1e-12 and b > 1e-12]
    return float(np.exp(np.mean([np.log(b / a) for a, b in pairs]))) if pairs else None


# -- Theorem 5.1's localization term -------------------------------------------------------------------------


def gap(mdp: NetworkedMDP, radii, iterations: int, eta: float, w_radius: float, sampled_iterations: int,
        samples: int, seed: int, alphas=None, progress_fn: Progress = None) -> dict:
    """For each radius: Algorithm 1's optimality gap per iteration with exact advantages (and, when
    ``sampled_iterations`` > 0, with the sampler), the final gap, and the localization term of (11)."""
    model = GlobalModel(mdp)
    v_star = model.optimal_value()
    rows = []
    for r in radii:
        pc = dnpg.policy_class(mdp, r, None if alphas is None else alphas[: r + 1])
        theta, curve = run_exact(model, pc, iterations, eta, w_radius, progress_fn=progress_fn)
        row = {"radius": r, "exact_gap": [v_star - c["value"] for c in curve], "fit_error": [c.get("fit_error") for c in curve[:-1]]}
        if sampled_iterations:
            _, scurve, timing = run_sampled(mdp, pc, sampled_iterations, eta, w_radius, samples, seed + r,
                                            value_of=lambda th: dnpg.exact_value(model, pc, th), progress_fn=progress_fn)
            row["sampled_gap"] = [v_star - c["value"] for c in scurve]
            row["sampled_timing"] = timing
        # (11)'s localization term at the beta best for its Q part; the V part needs the final policy's xi
        q_term, beta = decay_bound(mdp, r)
        xi = policy_xi(model, pc, theta, beta) if math.isfinite(beta) else math.inf
        v_term = decay_bound(mdp, r, xi=xi, which="v", betas=[beta])[0] if math.isfinite(beta) else math.inf
        row.update({"final_exact_gap": row["exact_gap"][-1], "localization_beta": beta, "policy_xi": xi,
                    "localization_q_part": q_term / (1 - mdp.gamma), "localization_v_part": v_term / (1 - mdp.gamma),
                    "localization_term": (q_term + v_term) / (1 - mdp.gamma)})
        if sampled_iterations:
            row["final_sampled_gap"] = row["sampled_gap"][-1]
        rows.append(row)
    return {"optimal_value": v_star, "rows": rows}


# -- cost against K -------------------------------------------------------------------------------------------


def matched_samples(n_agents: int, samples: int, w_radius: float, bound: float, gamma: float) -> int:
    """Samples that give centralized NPG (ball sqrt(K) W, features bound sqrt(K) B) the same Corollary 5.2
    statistical-error bound as one agent of the decentralized algorithm with ``samples``."""
    target = dnpg.statistical_error_bound(w_radius, bound, gamma, samples)
    big = dnpg.statistical_error_bound(math.sqrt(n_agents) * w_radius, math.sqrt(n_agents) * bound, gamma, 1)
    return int(math.ceil((big / target) ** 2))


def scaling(make_mdp: Callable[[int], NetworkedMDP], agents, radius: int, iterations: int, samples: int,
            eta: float, w_radius: float, seed: int, exact_agents=(), centralized_agents=(),
            max_seconds: float = 120.0, alphas=None, progress_fn: Progress = None) -> dict:
    """Seconds per iteration against K. Decentralized (sampler): every K in ``agents``. Centralized NPG:
    exact on ``exact_agents`` (enumeration; skipped after a size that took more than ``max_seconds`` per
    iteration), sampled on ``centralized_agents`` at ``matched_samples`` (skipped, with the prediction
    recorded, when the last measured size predicts more than ``max_seconds`` per iteration)."""
    rows = []
    for k in agents:
        mdp = make_mdp(k)
        pc = dnpg.policy_class(mdp, radius, alphas)
        _, _, t = run_sampled(mdp, pc, iterations, eta, w_radius, samples, seed, progress_fn=progress_fn)
        rows.append({"method": "decentralized (sampled)", "agents": k, "samples": samples, **t,
                     "per_agent_s": t["per_iteration_s"] / k})
    too_slow = False
    for k in exact_agents:
        if too_slow:
            rows.append({"method": "centralized (exact)", "agents": k, "skipped": f"a smaller K took > {max_seconds} s"})
            continue
        mdp = make_mdp(k)
        pc = dnpg.policy_class(mdp, radius, alphas)
        t0 = time.perf_counter()
        model = GlobalModel(mdp)
        build = time.perf_counter() - t0
        theta = dnpg.uniform_parameters(mdp, pc)
        times = []
        for _ in range(iterations):
            t0 = time.perf_counter()
            theta, _ = dnpg.exact_iteration(model, pc, theta, eta, w_radius, centralized=True)
            times.append(time.perf_counter() - t0)
            if progress_fn:
                progress_fn(1)
        per = float(np.median(times))
        rows.append({"method": "centralized (exact)", "agents": k, "model_build_s": build, "per_iteration_s": per,
                     "per_agent_s": per / k})
        too_slow = per > max_seconds
        del model
    last = None  # (K, samples, seconds per iteration) of the last centralized sampled size measured
    for k in centralized_agents:
        mdp = make_mdp(k)
        pc = dnpg.policy_class(mdp, radius, alphas)
        n = matched_samples(k, samples, w_radius, pc.feature_bound, mdp.gamma)
        if last is not None:
            # one draw simulates K agents and the joint SGD step touches K blocks: cost ~ samples x K
            predicted = last[2] * (n / last[1]) * (k / last[0])
            if predicted > max_seconds:
                rows.append({"method": "centralized (sampled, matched eps_stat)", "agents": k, "samples": n,
                             "predicted_per_iteration_s": predicted, "predicted_per_agent_s": predicted / k,
                             "skipped": f"predicted {predicted:.0f} s per iteration > max_seconds {max_seconds:g}"})
                continue
        _, _, t = run_sampled(mdp, pc, 2, eta, w_radius, n, seed, centralized=True, progress_fn=progress_fn)
        rows.append({"method": "centralized (sampled, matched eps_stat)", "agents": k, "samples": n, **t,
                     "per_agent_s": t["per_iteration_s"] / k})
        last = (k, n, t["per_iteration_s"])
    return {"radius": radius, "iterations": iterations, "rows": rows}


# -- Remark 3.1 -------------------------------------------------------------------------------------------------


def single_agent(mdp: NetworkedMDP, k: int) -> NetworkedMDP:
    """Agent k of a kappa = 0 network as a network of its own (its kernel no longer reads any neighbour)."""
    kernel = mdp.kernel[k][:, :, :1, :][None]
    return NetworkedMDP(ring(1), kernel, mdp.reward[k][None], 0.0, mdp.gamma, mdp.initial)


def independence(mdp: NetworkedMDP, iterations: int, eta: float, w_radius: float, progress_fn: Progress = None) -> dict:
    """Algorithm 1 (r = 0, exact) on the kappa = 0 network against K single-agent NPG runs: the largest
    parameter and value differences after ``iterations``."""
    if mdp.kappa != 0:
        raise ValueError("independence needs a kappa = 0 network")
    model = GlobalModel(mdp)
    pc = dnpg.policy_class(mdp, 0)
    theta, curve = run_exact(model, pc, iterations, eta, w_radius, progress_fn=progress_fn)
    diffs, values = [], []
    for k in range(mdp.n_agents):
        one = single_agent(mdp, k)
        th1, c1 = run_exact(GlobalModel(one), dnpg.policy_class(one, 0), iterations, eta, w_radius, progress_fn=progress_fn)
        diffs.append(float(np.abs(th1[0] - theta[k]).max()))
        values.append(c1[-1]["value"])
    # the network's value is the mean of its agents' values when they are independent
    return {"agents": mdp.n_agents, "iterations": iterations, "max_parameter_difference": max(diffs),
            "network_value": curve[-1]["value"], "mean_single_agent_value": float(np.mean(values)),
            "value_difference": abs(curve[-1]["value"] - float(np.mean(values)))}


__all__ = ["decay", "gap", "scaling", "independence", "matched_samples", "policy_xi", "run_exact", "run_sampled",
           "single_agent", "Graph"]
