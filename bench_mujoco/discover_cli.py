"""``mpo discover RECIPE [key.sub=value ...] [--dry-run]``: an evolution-strategy search for a preference
objective on the bench (``kind: discover`` recipes, docs/discovery.md). Light at import time; jax and
mujoco load inside the command."""

from __future__ import annotations

from mpo.cli_args import add_recipe_arguments, non_negative_int, positive_int, recipe_command


def _start(args) -> None:
    """XLA:CPU pinned before JAX starts; with several processes, jax.distributed started."""
    from mpo.errors import ConfigError

    from .xla_cpu import pin_xla_cpu

    pin_xla_cpu()
    if args.coordinator and (args.num_processes is None or args.process_id is None):
        raise ConfigError("--coordinator needs --num-processes and --process-id (or use --distributed alone "
                          "for jax.distributed's auto-detection)")
    if args.distributed or args.coordinator:
        from mpo import distributed

        distributed.initialize(args.coordinator, args.num_processes, args.process_id)


cmd_discover = recipe_command("bench_mujoco.discover:load_recipe", "bench_mujoco.discover_recipe:resolved",
                              "bench_mujoco.discover:run", "objective.json, fitness.png, landscape.png, comparison/",
                              _start)


def cmd(args) -> int:
    """The whole discovery, or with ``--compare FILE`` its comparison alone for an objective file."""
    if args.compare is None:
        return cmd_discover(args)

    def resolve(recipe, source):  # --dry-run prints the comparison's bench recipe
        from .discover import compare_recipe

        return compare_recipe(recipe, args.compare, source)

    def run(recipe, source):
        from .discover import compare

        return compare(recipe, args.compare, source=source)

    return recipe_command("bench_mujoco.discover:load_recipe", resolve, run, "table.md, plot.png, results.json",
                          _start)(args)


def register(sub) -> None:
    s = sub.add_parser("discover", help="search preference objectives with evolution strategies on the bench",
                       description="mpo discover RECIPE searches the space a kind: discover recipe names, saves the "
                                   "strategy's mean as an objective file and compares it, retrained with fresh seeds, "
                                   "with the baselines (docs/discovery.md).")
    add_recipe_arguments(s, "a discovery (kind: discover)", "generations=4, strategy.population=8")
    s.add_argument("--compare", metavar="OBJECTIVE_FILE",
                   help="skip the search: retrain this objective file (e.g. recipes/discover/found/*.json) with the "
                        "comparison's fresh seeds beside the recipe's baselines, into <output_dir>-compare-<file stem>")
    g = s.add_argument_group("several processes (hosts): mpo.distributed, docs/discovery.md")
    g.add_argument("--coordinator", metavar="HOST:PORT", help="process 0's address; every process passes the same")
    g.add_argument("--num-processes", type=positive_int, metavar="N")
    g.add_argument("--process-id", type=non_negative_int, metavar="I")
    g.add_argument("--distributed", action="store_true", help="jax.distributed.initialize() with auto-detection")
    s.set_defaults(fn=cmd)
