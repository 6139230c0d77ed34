"""What every plot of the project shares: matplotlib without a display, atomic PNG writes (never a
half-written figure beside a finished run), and an evolution strategy's fitness curve (``mpo.es``'s
``generations.jsonl`` rows), for ``mpo discover`` and ``mpo rl``'s searches alike."""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger("mpo.plots")


def pyplot():
    """matplotlib.pyplot on the Agg backend, or None where matplotlib is missing (plots are skipped)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("matplotlib is not installed: no plot (pip install 'mirror-po[plot]')")
        return None
    return plt


def save(fig, path: Path, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` as a PNG through a temporary file (``run_folder.atomic_path``), then close it."""
    from .run_folder import atomic_path

    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        pyplot().close(fig)
    return Path(path)


def plot_fitness(path: Path, generations: list[dict], title: str, ylabel: str = "fitness") -> Path | None:
    """Best, mean, median and worst fitness per generation."""
    plt = pyplot()
    if plt is None:
        return None
    g = [x["generation"] for x in generations]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for key, style in (("best", "-"), ("mean", "-"), ("median", "--"), ("worst", ":")):
        ax.plot(g, [float("nan") if x[key] is None else x[key] for x in generations], style, lw=1, label=key)
    ax.set_xlabel("generation")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title}: fitness per generation (the best is selection-biased)", fontsize=9)
    ax.legend(fontsize=7)
    return save(fig, path)
