"""``mpo train RECIPE [key.sub=value ...]``: the LLM front end's subcommand.

Imports only argparse-level modules: torch, transformers and TRL load inside the command, after the
recipe has been validated.
"""

from __future__ import annotations


def cmd_train(args) -> int:
    from .recipe import load_recipe

    recipe = load_recipe(args.recipe, args.overrides)  # validated before anything heavy loads
    if args.dry_run:
        from mpo.inputs import path_name
        from .recipe import resolved as _resolved

        path_name(_resolved(recipe, args.recipe).name, "name", "it names the run and its default output_dir")
        from mpo.recipe import dump_yaml

        from .recipe import resolved

        print(dump_yaml(resolved(recipe, args.recipe)), end="")
        return 0
    from .runner import train

    import os

    run_dir = train(recipe, source=args.recipe)
    if os.environ.get("RANK", "0") == "0":  # once, under torchrun / accelerate launch
        print(f"run folder: {run_dir}")
    return 0


def register(sub) -> None:
    s = sub.add_parser("train", help="fine-tune a causal LM with an mpo objective from a recipe (TRL + LoRA)",
                       description="Train the stages of an LLM recipe (kind: llm) into its output_dir. Running the "
                                   "same recipe again resumes an interrupted run from its last checkpoint. "
                                   "Multi-GPU: accelerate launch --config_file recipes/accelerate/<cfg>.yaml "
                                   "-m mpo.cli train RECIPE (see docs/llm.md).")
    s.add_argument("recipe", help="an LLM recipe YAML file (recipes/llm/...)")
    s.add_argument("overrides", nargs="*", metavar="key.sub=value",
                   help="recipe overrides, values read as YAML (stages.1.learning_rate=5e-7, objective.params.beta=0.1)")
    s.add_argument("--dry-run", action="store_true", help="validate and print the resolved recipe, train nothing")
    s.set_defaults(fn=cmd_train)
