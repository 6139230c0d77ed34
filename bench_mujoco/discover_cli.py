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
    if args.distributed or args.coordinator:
        from mpo import distributed

        if args.coordinator and (args.num_processes is None or args.process_id is None):
            from mpo.errors import ConfigError

            raise ConfigError("--coordinator needs --num-processes and --process-id (or use --distributed alone "
                              "for jax.distributed's auto-detection)")
        distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    run_dir = run(recipe, source=args.recipe)
    table = run_dir / "table.md"
    if table.exists():
        print(table.read_text())
    print(f"run folder: {run_dir} (objective.json, fitness.png, landscape.png, comparison/)")
    return 0


def register(sub) -> None:
    from mpo.cli_args import non_negative_int, positive_int

    s = sub.add_parser("discover", help="search preference objectives with evolution strategies on the bench",
                       description="mpo discover RECIPE searches the space a kind: discover recipe names, saves the "
                                   "strategy's mean as an objective file and compares it, retrained with fresh seeds, "
                                   "with the baselines (docs/discovery.md).")
    s.add_argument("recipe", help="a discovery recipe YAML file (recipes/discover/...)")
    s.add_argument("overrides", nargs="*", metavar="key.sub=value",
                   help="recipe overrides, values read as YAML (generations=4, strategy.population=8)")
    s.add_argument("--dry-run", action="store_true", help="validate and print the resolved recipe, run nothing")
    g = s.add_argument_group("several processes (hosts): mpo.distributed, docs/discovery.md")
    g.add_argument("--coordinator", metavar="HOST:PORT", help="process 0's address; every process passes the same")
    g.add_argument("--num-processes", type=positive_int, metavar="N")
    g.add_argument("--process-id", type=non_negative_int, metavar="I")
    g.add_argument("--distributed", action="store_true", help="jax.distributed.initialize() with auto-detection")
    s.set_defaults(fn=cmd_discover)
