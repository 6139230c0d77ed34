"""``mpo train RECIPE [key.sub=value ...]``: the LLM front end's subcommand.

Imports only argparse-level modules: torch, transformers and TRL load inside the command, after the
recipe has been validated.
"""

from __future__ import annotations

from mpo.cli_args import add_recipe_arguments, recipe_command


cmd_train = recipe_command("llm.recipe:load_recipe", "llm.recipe:resolved", "llm.runner:train")


def register(sub) -> None:
    s = sub.add_parser("train", help="fine-tune a causal LM with an mpo objective from a recipe (TRL + LoRA)",
                       description="Train the stages of an LLM recipe (kind: llm) into its output_dir. Running the "
                                   "same recipe again resumes an interrupted run from its last checkpoint. "
                                   "Multi-GPU: accelerate launch --config_file recipes/accelerate/<cfg>.yaml "
                                   "-m mpo.cli train RECIPE (see docs/llm.md).")
    add_recipe_arguments(s, "an LLM (kind: llm)", "stages.1.learning_rate=5e-7, objective.params.beta=0.1", "train nothing")
    s.set_defaults(fn=cmd_train)
