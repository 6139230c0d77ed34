"""What every ``mpo`` subcommand shares on the command line: argument types for numbers with a range (a
value out of range is refused by argparse, exit status 2, naming the option and the range, before any
work starts), and the shape of a recipe command (``mpo bench|discover|rl|train RECIPE [key.sub=value
...] [--dry-run]``)."""

from __future__ import annotations

import argparse
import importlib
import math
import os
from typing import Callable


def add_recipe_arguments(parser, what: str, example: str, nothing: str = "run nothing") -> None:
    """The recipe file, its overrides and ``--dry-run``."""
    parser.add_argument("recipe", help=f"{what} recipe YAML file")
    parser.add_argument("overrides", nargs="*", metavar="key.sub=value",
                        help=f"recipe overrides, values read as YAML ({example})")
    parser.add_argument("--dry-run", action="store_true", help=f"validate and print the resolved recipe, {nothing}")


def _named(ref: str | Callable) -> Callable:
    if callable(ref):
        return ref
    module, attr = ref.split(":")
    return getattr(importlib.import_module(module), attr)


def recipe_command(load: str, resolve: str | Callable, run: str | Callable, outputs: str = "", before_run: Callable | None = None):
    """``cmd(args)`` for a recipe command. ``load``, ``resolve`` and ``run`` name functions as
    ``"module:function"`` (or are the functions), imported when the command runs (so ``mpo --help`` stays light):
    ``load(path, overrides)`` validates before anything heavy loads; ``--dry-run`` prints
    ``resolve(recipe, source)``; otherwise ``before_run(args)``, then ``run(recipe, source=path)``
    returns the run folder, whose ``table.md`` (if any) is printed with the folder (by the main
    process only, under torchrun or accelerate)."""

    def cmd(args) -> int:
        recipe = _named(load)(args.recipe, args.overrides)
        if args.dry_run:
            from .recipe import print_resolved

            print_resolved(_named(resolve)(recipe, args.recipe))
            return 0
        if before_run is not None:
            before_run(args)
        run_dir = _named(run)(recipe, source=args.recipe)
        if os.environ.get("RANK", "0") == "0":
            table = run_dir / "table.md"
            if table.exists():
                print(table.read_text())
            print(f"run folder: {run_dir}" + (f" ({outputs})" if outputs else ""))
        return 0

    return cmd


def _number(kind, text: str):
    try:
        x = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if kind is float and not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return x


def positive_int(text: str) -> int:
    x = _number(int, text)
    if x < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return x


def non_negative_int(text: str) -> int:
    x = _number(int, text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text}")
    return x


def positive_float(text: str) -> float:
    x = _number(float, text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return x


def finite_float(text: str) -> float:
    return _number(float, text)


def fraction(text: str) -> float:
    x = _number(float, text)
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text}")
    return x
