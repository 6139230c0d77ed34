"""What every ``mpo rl`` method's plots share: matplotlib without a display, atomic PNG writes, and an
evolution strategy's fitness curve."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """matplotlib.pyplot on the Agg backend, or None where matplotlib is missing (plots are skipped)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def save(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` through a temporary file (never a half-written PNG), then close it."""
    plt = pyplot()
    path = Path(path)
    tmp = path.with_suffix(".tmp.png")
    fig.tight_layout()
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return path


def plot_fitness(path: Path, generations: list[dict], title: str, ylabel: str = "fitness") -> None:
    """Best, mean, median and worst fitness per generation (``mpo.es``'s generations.jsonl lines)."""
    plt = pyplot()
    if plt is None:
        return
    g = [x["generation"] for x in generations]
    fig, ax = plt.subplots(figsize=(6, 4))
    for key in ("best", "mean", "median", "worst"):
        ax.plot(g, [float("nan") if x[key] is None else x[key] for x in generations], lw=1, label=key)
    ax.set_xlabel("generation")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7)
    save(fig, path)
