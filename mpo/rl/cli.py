"""``mpo rl RECIPE [key.sub=value ...] [--dry-run]``: the RL companion's runs (``kind: rl`` recipes).
Light at import time (argparse only); JAX loads inside the command."""

from __future__ import annotations


def cmd_rl(args) -> int:
    from .runner import load_recipe

    recipe = load_recipe(args.recipe, args.overrides)  # validated before anything heavy loads
    if args.dry_run:
        from mpo.recipe import print_resolved

        from .recipe import resolved

        print_resolved(resolved(recipe))
        return 0
    from .runner import run

    run_dir = run(recipe, source=args.recipe)
    table = run_dir / "table.md"
    if table.exists():
        print(table.read_text())
    print(f"run folder: {run_dir} (table.md, *.json, *.png)")
    return 0


def register(sub) -> None:
    s = sub.add_parser("rl", help="the RL companion (mpo/rl/): decentralized NPG checks from a kind: rl recipe",
                       description="mpo rl RECIPE runs the checks a kind: rl recipe names (docs/rl.md).")
    s.add_argument("recipe", help="an RL recipe YAML file (recipes/rl/...)")
    s.add_argument("overrides", nargs="*", metavar="key.sub=value",
                   help="recipe overrides, values read as YAML (network.kappa=0.2, checks.scaling=null)")
    s.add_argument("--dry-run", action="store_true", help="validate and print the resolved recipe, run nothing")
    s.set_defaults(fn=cmd_rl)
