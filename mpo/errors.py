"""The project's exceptions: few, and each message names what is wrong and how to fix it."""

from __future__ import annotations

import difflib
from typing import Iterable


class MPOError(Exception):
    """Base class of every error this project raises on purpose."""


class ConfigError(MPOError, ValueError):
    """A name, key, hyper-parameter or value that is not valid (objective, recipe, option)."""


class InputError(MPOError, ValueError):
    """A batch or dataset row that lacks what the computation needs, or has the wrong shape."""


class NonFiniteError(MPOError):
    """A training loss or gradient norm became NaN or infinite; the run is stopped and marked failed."""


class FileFormatError(MPOError, ValueError):
    """A file on disk that is not in the documented format."""


def nearest(name: str, choices: Iterable[str]) -> str:
    """A ' Did you mean ...?' hint for a misspelt name, or '' when nothing is close."""
    close = difflib.get_close_matches(str(name), sorted(choices), n=1, cutoff=0.5)
    return f" Did you mean {close[0]!r}?" if close else ""


def check_positive(obj, integers: Iterable[str] = (), numbers: Iterable[str] = ()) -> None:
    """A config dataclass's fields that must be positive integers (bools refused) or positive numbers:
    a ConfigError naming the first that is not, never a TypeError from comparing a string."""
    for k in integers:
        v = getattr(obj, k)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ConfigError(f"{k}: expected a positive integer, got {v!r}")
    for k in numbers:
        v = getattr(obj, k)
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0):
            raise ConfigError(f"{k}: expected a number > 0, got {v!r}")
