"""``mpo discover RECIPE [key.sub=value ...] [--dry-run]``: an evolution-strategy search for a preference
objective on the bench (``kind: discover`` recipes, docs/discovery.md). Light at import time; jax and
mujoco load inside the command."""

from __future__ import annotations


def cmd_discover(args) -> int:
    from .discover import load_recipe

    recipe = load_recipe(args.recipe, args.overrides)  # validated before anything heavy loads
    if args.dry_run:
        from mpo.recipe import print_resolved

        from .discover_recipe import resolved

        print_resolved(resolved(recipe, args.recipe))
        return 0
    from .discover import run
    from .offline import pin_xla_cpu

    pin_xla_cpu()
    run_dir = run(recipe, source=args.recipe)
    table = run_dir / "table.md"
    if table.exists():
        print(table.read_text())
    print(f"run folder: {run_dir} (objective.json, fitness.png, landscape.png, comparison/)")
    return 0


def register(sub) -> None:
    s = sub.add_parser("discover", help="search preference objectives with evolution strategies on the bench",
                       description="mpo discover RECIPE searches the space a kind: discover recipe names, saves the "
                                   "strategy's mean as an objective file and compares it, retrained with fresh seeds, "
                                   "with the baselines (docs/discovery.md).")
    s.add_argument("recipe", help="a discovery recipe YAML file (recipes/discover/...)")
    s.add_argument("overrides", nargs="*", metavar="key.sub=value",
                   help="recipe overrides, values read as YAML (generations=4, strategy.population=8)")
    s.add_argument("--dry-run", action="store_true", help="validate and print the resolved recipe, run nothing")
    s.set_defaults(fn=cmd_discover)
