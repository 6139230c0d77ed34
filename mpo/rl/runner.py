"""``mpo rl RECIPE``: read a ``kind: rl`` recipe and run its method, each in a module of its own:
``dnpg`` (chapter 2's checks, ``dnpg_run``), ``ampo`` (``ampo_run``), ``ampo_search`` and ``pmd_search``
(the mirror-map searches, ``ampo_search``, ``pmd_search``)."""

from __future__ import annotations

from pathlib import Path

from mpo.recipe import load

from .recipe import RLRecipe


def load_recipe(path, overrides=()) -> RLRecipe:
    """Read, override and validate a ``kind: rl`` recipe file (``mpo.recipe.load``)."""
    return load(path, list(overrides), kind="rl")


def run(recipe: RLRecipe, source: str | None = None) -> Path:
    """Run the recipe's method; returns the run folder."""
    if recipe.method == "ampo":
        from .ampo_run import run as run_ampo

        return run_ampo(recipe, source)
    if recipe.method == "ampo_search":
        from .ampo_search import run as run_search

        return run_search(recipe, source)
    if recipe.method == "pmd_search":
        from .pmd_search import run as run_pmd_search

        return run_pmd_search(recipe, source)
    from .dnpg_run import run as run_dnpg

    return run_dnpg(recipe, source)
