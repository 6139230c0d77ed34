"""``mpo rl RECIPE [key.sub=value ...] [--dry-run]``: the RL companion's runs (``kind: rl`` recipes).
Light at import time (argparse only); JAX loads inside the command."""

from __future__ import annotations

from ..cli_args import add_recipe_arguments, recipe_command

cmd_rl = recipe_command("mpo.rl.runner:load_recipe", "mpo.rl.recipe:resolved", "mpo.rl.runner:run", "table.md, *.json, *.png")


def register(sub) -> None:
    s = sub.add_parser("rl", help="the RL companion (mpo/rl/): AMPO and policy mirror descent with general "
                                  "mirror maps, their mirror-map searches, and the decentralized NPG checks, "
                                  "from a kind: rl recipe",
                       description="mpo rl RECIPE runs the checks a kind: rl recipe names (docs/rl.md).")
    add_recipe_arguments(s, "an RL (kind: rl)", "network.kappa=0.2, checks.scaling=null")
    s.set_defaults(fn=cmd_rl)
