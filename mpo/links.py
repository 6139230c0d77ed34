"""Increasing links g applied to reward differences (equation 9 of the MPO chapter).

The objective maximises E[g(r(tau_w) - r(tau_l))]; the loss is its negative. ``logsigmoid`` is the
Bradley-Terry likelihood (DPO), ``identity`` keeps pushing without saturating (LPO-like).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from .errors import ConfigError, nearest
from .numerics import logsigmoid

LINKS: dict[str, tuple[str, Callable[[Any, Any], Any]]] = {
    "logsigmoid": ("g(x) = log sigmoid(x)", logsigmoid),
    "identity": ("g(x) = x", lambda xp, x: x),
}


@dataclass(frozen=True)
class Link:
    """A named increasing link g."""

    name: str

    def __post_init__(self):
        if self.name not in LINKS:
            raise ConfigError(f"unknown link g {self.name!r}; known: {', '.join(LINKS)}.{nearest(self.name, LINKS)}")

    def __call__(self, xp, x):
        return LINKS[self.name][1](xp, x)

    def to_dict(self) -> dict:
        return {"name": self.name}

    def describe(self) -> str:
        return self.name


def list_links() -> list[str]:
    return list(LINKS)
