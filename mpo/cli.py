"""The ``mpo`` command line. Each subcommand is a small function; heavy imports happen inside it.

    mpo objectives [--json]                         every objective, its hyper-parameters and defaults
    mpo plot-objective OBJ [key=value ...] [--out]  gradient landscape of a named or saved objective
    mpo demo [--out DIR]                            gradient landscapes of four objectives and the objective table
    mpo validate RECIPE...                          check recipes of any kind without running them
    mpo bench RECIPE [key=value ...]                a MuJoCo bench comparison (``mpo bench run``)
    mpo rl RECIPE [key=value ...]                   the RL companion's checks (``mpo.rl``)
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys
from pathlib import Path

from . import landscape
from .cli_args import finite_float, fraction, positive_float, positive_int
from .errors import ConfigError, MPOError
from .mirror_maps import MAPS
from .links import LINKS
from .objective_file import load_objective
from .objectives import SPECS, Objective, objective
from .provenance import run_info
from .run_folder import write_json_atomic
from .recipe import parse_key_values

log = logging.getLogger("mpo")

# The core's own command modules; front ends add theirs through the ``mpo.commands`` entry points
# (pyproject.toml). A command module has ``register(subparsers)`` and may have ``expand_argv(argv)``.
CORE_COMMANDS = ("mpo.rl.cli",)


def command_modules() -> list[str]:
    from importlib.metadata import entry_points

    return [ep.value for ep in entry_points(group="mpo.commands")] + list(CORE_COMMANDS)


def parse_overrides(items: list[str]) -> dict:
    """``key=value`` hyper-parameters as a mapping (``mpo.recipe.parse_key_values``)."""
    return dict(parse_key_values(items, "hyper-parameters"))


def resolve_objective(spec: str, overrides: dict) -> Objective:
    """A named objective with overrides, or one loaded from an objective file (overrides on top)."""
    path = Path(spec)
    if spec.endswith(".json") or path.is_file():
        obj = load_objective(path)
        return obj.replace(**overrides) if overrides else obj
    return objective(spec, **overrides)


# -- mpo objectives ------------------------------------------------------------------------------


def objectives_table() -> dict:
    rows = []
    for name, s in SPECS.items():
        rows.append({
            "name": name, "loss": s.formula, "source": s.source,
            "hyperparameters": {k: (p.default if not hasattr(p.default, "to_dict") else p.default.to_dict())
                                for k, p in s.params.items()},
            "needs_reference": s.needs_reference, "needs_lengths": s.needs_lengths,
            "needs_progress": s.needs_progress, "doc": s.doc,
        })
    maps = {k: {"potential": d.potential, "mirror_map": d.mirror_map, "params": dict(d.params),
                "probability_domain": d.probability_domain} for k, d in MAPS.items()}
    return {"objectives": rows, "mirror_maps": maps, "links": {k: v[0] for k, v in LINKS.items()}}


def cmd_objectives(args) -> int:
    table = objectives_table()
    if args.json:
        print(json.dumps(table, indent=1))
        return 0
    for r in table["objectives"]:
        needs = [w for w, f in (("reference", r["needs_reference"]), ("lengths", r["needs_lengths"]),
                                ("progress", r["needs_progress"])) if f]
        hp = ", ".join(f"{k}={v}" for k, v in r["hyperparameters"].items()) or "-"
        print(f"{r['name']:<8} loss = {r['loss']}")
        print(f"{'':<8} {r['source']}; needs: {', '.join(needs) or 'log-likelihoods only'}")
        print(f"{'':<8} hyper-parameters: {hp}")
    print("\nmirror maps (psi, phi_inv), evaluated in log space:")
    for k, m in table["mirror_maps"].items():
        params = ", ".join(f"{a}={b}" for a, b in m["params"].items())
        print(f"  {k:<15} {m['potential']:<42} {'probability domain' if m['probability_domain'] else 'log domain'}"
              f"{'; ' + params if params else ''}")
    print("links (g): " + "; ".join(f"{k}: {v}" for k, v in table["links"].items()))
    return 0


# -- mpo plot-objective --------------------------------------------------------------------------


def cmd_plot_objective(args) -> int:
    if args.points < 2 or not args.range[0] < args.range[1]:
        raise ConfigError(f"--points {args.points} --range {args.range[0]:g} {args.range[1]:g}: need at least 2 points "
                          "and LO < HI")
    obj = resolve_objective(args.objective, parse_overrides(args.overrides))
    out = Path(args.out or f"{Path(args.objective).stem}_gradient.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    rng = tuple(args.range)
    landscape.plot_landscapes({obj.describe()[:80]: obj}, out, rng, None, args.points, args.ref, args.length,
                              args.progress, args.log)
    write_json_atomic(out.with_suffix(".json"), run_info(
        command="plot-objective", objective=obj.to_dict(), range=rng, points=args.points, ref=args.ref,
        length=args.length, progress=args.progress, output=str(out)))
    print(f"wrote {out} (and {out.with_suffix('.json')})")
    return 0


# -- mpo demo ----------------------------------------------------------------------------------------

DEMO_OBJECTIVES = {
    "SimPO (beta=2, gamma=1)": ("simpo", {"beta": 2.0, "gamma": 1.0}),
    "ORPO (lam=1)": ("orpo", {"lam": 1.0}),
    "DPO (beta=1)": ("dpo", {"beta": 1.0}),
    "TA-MPO sigmoid, t=0.8": ("ta_mpo", {"beta": 1.0, "schedule": "sigmoid"}),
}


def cmd_demo(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    objs = {title: objective(n, **hp) for title, (n, hp) in DEMO_OBJECTIVES.items()}
    png = landscape.plot_landscapes(objs, out / "gradient_landscapes.png", (-14.0, -8.0), None, 121, None, 1.0, 0.8)
    rows = ["| objective | loss | needs |", "|---|---|---|"]
    for r in objectives_table()["objectives"]:
        needs = [w for w in ("reference", "lengths", "progress") if r[f"needs_{w}"]]
        rows.append(f"| {r['name']} | `{r['loss']}` | {', '.join(needs) or '-'} |")
    (out / "objectives.md").write_text("\n".join(rows) + "\n")
    write_json_atomic(out / "run.json", run_info(command="demo", objectives={t: o.to_dict() for t, o in objs.items()},
                                                 range=[-14.0, -8.0], progress=0.8))
    print(f"wrote {png}, {out / 'objectives.md'} and {out / 'run.json'}")
    print(f"{len(SPECS)} objectives: {', '.join(SPECS)}")
    return 0


# -- mpo validate ----------------------------------------------------------------------------------------


def cmd_validate(args) -> int:
    from . import recipe

    failed = 0
    for path in args.recipes:
        try:
            recipe.validate_file(path, args.overrides)
            print(f"ok      {path}")
        except MPOError as e:
            failed += 1
            print(f"invalid {e}")
    print(f"{len(args.recipes) - failed} valid, {failed} invalid")
    return 2 if failed else 0


# -- entry point -------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mpo", description="Mirror Preference Optimization")
    p.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("objectives", help="list every objective with its hyper-parameters and defaults")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.set_defaults(fn=cmd_objectives)

    s = sub.add_parser("plot-objective", help="draw |grad loss| over (log pi(tau_w), log pi(tau_l)) to a PNG")
    s.add_argument("objective", help="an objective name (see `mpo objectives`) or an objective file (.json)")
    s.add_argument("overrides", nargs="*", help="hyper-parameters as key=value (YAML values)")
    s.add_argument("--out", help="PNG path (default: <objective>_gradient.png); a .json beside it records how")
    s.add_argument("--range", nargs=2, type=finite_float, default=(-14.0, -8.0), metavar=("LO", "HI"),
                   help="log-likelihood range of both axes, LO < HI (default: -14 -8, as Figure 5)")
    s.add_argument("--points", type=positive_int, default=121, help="grid points per axis (at least 2)")
    s.add_argument("--ref", type=finite_float, default=None, help="reference log-likelihood of both (default: mid-range)")
    s.add_argument("--length", type=positive_float, default=1.0, help="length of both completions (default: 1)")
    s.add_argument("--progress", type=fraction, default=0.5, help="training progress t in [0, 1] for TA-MPO (default: 0.5)")
    s.add_argument("--log", action="store_true", help="logarithmic colour scale")
    s.set_defaults(fn=cmd_plot_objective)

    s = sub.add_parser("demo", help="gradient landscapes of four objectives and the objective table (seconds; "
                                      "the quick-start comparison is mpo bench)")
    s.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    s.set_defaults(fn=cmd_demo)

    s = sub.add_parser("validate", help="check recipe files (any kind) without running them")
    s.add_argument("recipes", nargs="+", help="recipe YAML files")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="an override to validate with (repeatable)")
    s.set_defaults(fn=cmd_validate)

    # Each front end adds its own subcommands (mpo train, mpo eval, mpo bench, ...). Their cli modules
    # import only argparse-level things at import time; the heavy stacks load inside the commands.
    for module in _command_modules_loaded():
        module.register(sub)
    return p


def _command_modules_loaded():
    out = []
    for name in command_modules():
        try:
            out.append(importlib.import_module(name))
        except ModuleNotFoundError as e:  # a front end whose own dependencies are missing: its commands are absent
            log.debug("commands of %s not available: %s", name, e)
    return out


def own_loggers() -> list[str]:
    """The core's logger and each installed front end's (the top-level package of its command module)."""
    return sorted({"mpo", *(name.split(".")[0] for name in command_modules())})


def expand_argv(argv: list[str]) -> list[str]:
    """Each command module's shorthand (``mpo bench RECIPE`` = ``mpo bench run RECIPE``)."""
    for module in _command_modules_loaded():
        if hasattr(module, "expand_argv"):
            argv = module.expand_argv(argv)
    return list(argv)


def main(argv=None) -> int:
    argv = expand_argv(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    for name in own_loggers():  # ours at INFO (DEBUG with -v); libraries stay at WARNING
        logging.getLogger(name).setLevel(logging.DEBUG if args.verbose else logging.INFO)
    try:
        return args.fn(args)
    except MPOError as e:
        print(f"mpo {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
