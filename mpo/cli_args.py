"""Argument types every ``mpo`` subcommand uses for numbers with a range: a value out of range is refused
by argparse (exit status 2, naming the option and the range), before any work starts."""

from __future__ import annotations

import argparse
import math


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
