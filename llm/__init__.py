"""The LLM front end: fine-tune any Hugging Face causal LM with any ``mpo`` objective (TRL + LoRA).

    from llm import MPOTrainer                     # TRL's DPOTrainer, loss from an mpo objective
    trainer = MPOTrainer(model, args=DPOConfig(...), train_dataset=ds, processing_class=tok,
                         peft_config=LoraConfig(...), objective=mpo.objective("ta_mpo", schedule="sigmoid"))

    from llm import load_recipe, train             # recipes: mpo train recipes/llm/<recipe>.yaml
    run_dir = train("recipes/llm/gemma-7b_dpo-mix-7k_ta-mpo-sigmoid.yaml", ["stages.0.epochs=1"])

Importing ``llm`` is light: torch, transformers and TRL load on first use of ``MPOTrainer``, ``train``
or ``load_trained``. See docs/llm.md.
"""

from .recipe import LLMRecipe, load_recipe, recipe_from_dict

__all__ = ["MPOTrainer", "LLMRecipe", "load_recipe", "recipe_from_dict", "train", "load_trained"]


def __getattr__(name):
    if name == "MPOTrainer":
        from .trainer import MPOTrainer

        return MPOTrainer
    if name in ("train", "load_trained"):
        from . import runner as _runner

        return getattr(_runner, name)
    raise AttributeError(f"module 'llm' has no attribute {name!r}")
