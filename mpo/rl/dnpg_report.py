"""Tables (table.md) and plots (decay.png, gap.png, scaling.png) of an ``mpo rl`` dnpg run, from its JSON files."""

from __future__ import annotations

from pathlib import Path


def _num(x, fmt="{:.3g}"):
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    return fmt.format(x)


def _f(x):
    return float("inf") if x == "inf" else (float("nan") if x in ("nan", None) else float(x))


def tables(recipe, results: dict) -> str:
    n = recipe.network
    out = [f"# {recipe.name}: decentralized NPG checks (thesis chapter 2)", "",
           f"Network: {n.graph}, {n.rows * n.cols if n.graph == 'grid' else n.agents} agents, {n.n_states} states and "
           f"{n.n_actions} actions per agent, kappa {n.kappa}, gamma {n.gamma}, concentration {n.concentration}, "
           f"seed {n.seed}. Algorithm: eta {recipe.algorithm.eta}, W {recipe.algorithm.w_radius}, "
           f"N {recipe.algorithm.samples} samples per iteration.", ""]
    if "independence" in results:
        d = results["independence"]
        out += ["## Remark 3.1: kappa = 0 is K independent NPG runs", "",
                f"{d['agents']} agents, {d['iterations']} iterations of Algorithm 1 (r = 0, exact advantages) against "
                f"{d['agents']} single-agent NPG runs: largest parameter difference {d['max_parameter_difference']:.2e}, "
                f"network value {d['network_value']:.6f} against the single agents' mean {d['mean_single_agent_value']:.6f}.", ""]
    if "decay" in results:
        d = results["decay"]
        names = list(d["policies"])
        out += ["## Proposition 4.6: decay of Q and V with the radius r", "",
                "| r | bound c psi^(r+1) | " + " | ".join(f"Q diff, {p} | V diff, {p} | V bound, {p}" for p in names) + " |",
                "|---|---|" + "---|---|---|" * len(names)]
        for i, r in enumerate(d["radius"]):
            cells = [f"{_num(d['policies'][p]['q'][i])} | {_num(d['policies'][p]['v'][i])} | "
                     f"{_num(d['policies'][p]['v_bound'][i])}" for p in names]
            out.append(f"| {r} | {_num(d['q_bound'][i])} | " + " | ".join(cells) + " |")
        out.append("")
        for p in names:
            q = d["policies"][p]
            v = (f"V within its bound: {q['v_within_bound']}" if any(_f(b) < float("inf") for b in q["v_bound"])
                 else "no V bound at any r (this policy's xi makes gamma (rho + xi) >= 1)")
            out.append(f"- {p}: Q within the bound at every r: {q['q_within_bound']}; {v}; measured Q decay per hop "
                       f"{_num(q['q_decay_per_hop'])}.")
        out.append("")
    if "gap" in results:
        d = results["gap"]
        sampled = any("final_sampled_gap" in row for row in d["rows"])
        out += ["## Theorem 5.1: optimality gap against the radius r", "",
                f"V*(mu) = {d['optimal_value']:.6f}.", "",
                "| r | gap, exact advantages | " + (f"gap, sampled advantages (N = {d.get('samples')}) | " if sampled else "")
                + "c psi^(r+1) / (1 - gamma) | xi of the final policy | c' phi^(r+1) / (1 - gamma) |",
                "|---|---|" + ("---|" if sampled else "") + "---|---|---|"]
        for row in d["rows"]:
            out.append(f"| {row['radius']} | {_num(row['final_exact_gap'])} | "
                       + (f"{_num(row.get('final_sampled_gap'))} | " if sampled else "")
                       + f"{_num(row['localization_q_part'])} | {_num(row['policy_xi'])} | "
                         f"{_num(row['localization_v_part'])} |")
        out += ["", "The localization term of (11) is the sum of the last two columns (inf where gamma (rho + xi) >= 1, "
                    "Proposition 4.6's condition for V)."]
        out.append("")
    if "scaling" in results:
        d = results["scaling"]
        out += ["## Cost of one iteration against K", "",
                f"Radius {d['radius']}; machine: {d.get('machine', {}).get('cpus', '?')} CPUs. "
                "Per iteration: median over the timed iterations after the first (which includes compilation).", "",
                "| method | K | samples | s per iteration | s per agent | first iteration (compile) s |",
                "|---|---|---|---|---|---|"]
        for row in d["rows"]:
            if "skipped" in row:
                pred = row.get("predicted_per_agent_s")
                out.append(f"| {row['method']} | {row['agents']} | {row.get('samples', '-')} | skipped: {row['skipped']} | "
                           + (f"({_num(pred)} predicted) | |" if pred is not None else " | |"))
                continue
            out.append(f"| {row['method']} | {row['agents']} | {row.get('samples', '-')} | "
                       f"{_num(row['per_iteration_s'])} | {_num(row['per_agent_s'])} | {_num(row.get('first_s'))} |")
        out.append("")
    return "\n".join(out)


def plots(run_dir: Path, results: dict) -> list[Path]:
    from mpo.plots import pyplot, save

    plt = pyplot()
    if plt is None:
        return []
    written = []
    if "decay" in results:
        d = results["decay"]
        fig, ax = plt.subplots(figsize=(6, 4))
        r = d["radius"]
        ax.plot(r, [_f(x) for x in d["q_bound"]], "k--", label="Prop. 4.6 bound c psi^(r+1)")
        positive = lambda xs: [_f(x) if _f(x) > 0 else float("nan") for x in xs]  # noqa: E731 (0: N^r_k is everyone)
        for name, p in d["policies"].items():
            ax.plot(r, positive(p["q"]), "o-", label=f"max Q diff, {name}")
            ax.plot(r, positive(p["v"]), "s:", label=f"max V diff, {name}")
        ax.set_yscale("log")
        ax.set_xticks(r)
        ax.set_xlabel("radius r (a difference of exactly 0, where N^r_k is the whole network, is not drawn)")
        ax.set_ylabel("max difference over pairs equal on N^r_k")
        ax.set_title("Decay of Q and V with distance")
        ax.legend(fontsize=7)
        written.append(save(fig, run_dir / "decay.png"))
    if "gap" in results:
        d = results["gap"]
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
        for row in d["rows"]:
            (line,) = a1.plot([max(_f(x), 1e-12) for x in row["exact_gap"]], label=f"r = {row['radius']}, exact")
            if "sampled_gap" in row:
                a1.plot([max(_f(x), 1e-12) for x in row["sampled_gap"]], ":", color=line.get_color(),
                        label=f"r = {row['radius']}, sampled")
        a1.set_yscale("log")
        a1.set_xlabel("iteration t")
        a1.set_ylabel("V*(mu) - V^(t)(mu)")
        a1.set_title("Algorithm 1: optimality gap")
        a1.legend(fontsize=7)
        radii = [row["radius"] for row in d["rows"]]
        a2.plot(radii, [max(_f(row["final_exact_gap"]), 1e-12) for row in d["rows"]], "o-", label="final gap, exact")
        if all("final_sampled_gap" in row for row in d["rows"]):
            a2.plot(radii, [max(abs(_f(row["final_sampled_gap"])), 1e-12) for row in d["rows"]], "s:",
                    label="|final gap|, sampled")
        a2.plot(radii, [_f(row["localization_q_part"]) for row in d["rows"]], "k--", label="c psi^(r+1) / (1 - gamma)")
        a2.set_yscale("log")
        a2.set_xticks(radii)
        a2.set_xlabel("radius r")
        a2.set_title("Final gap against r")
        a2.legend(fontsize=7)
        written.append(save(fig, run_dir / "gap.png"))
    if "scaling" in results:
        d = results["scaling"]
        fig, ax = plt.subplots(figsize=(6, 4))
        for method in dict.fromkeys(row["method"] for row in d["rows"]):
            rows = [row for row in d["rows"] if row["method"] == method and "skipped" not in row]
            if rows:
                (line,) = ax.plot([row["agents"] for row in rows], [row["per_agent_s"] for row in rows], "o-",
                                  label=method)
                pred = [row for row in d["rows"] if row["method"] == method and "predicted_per_agent_s" in row]
                if pred:
                    ax.plot([rows[-1]["agents"]] + [row["agents"] for row in pred],
                            [rows[-1]["per_agent_s"]] + [_f(row["predicted_per_agent_s"]) for row in pred], "x:",
                            color=line.get_color(), label=f"{method}, predicted (not run)")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("agents K")
        ax.set_ylabel("seconds per iteration per agent")
        ax.set_title("Cost per agent against the network size")
        ax.legend(fontsize=7)
        written.append(save(fig, run_dir / "scaling.png"))
    return written


def write_report(run_dir: Path, recipe, results: dict) -> None:
    from mpo.run_folder import write_text_atomic

    write_text_atomic(run_dir / "table.md", tables(recipe, results) + "\n")
    plots(run_dir, results)
