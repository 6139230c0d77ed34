"""Gradient landscapes: |grad of the loss| over (log pi(tau_w), log pi(tau_l)), as in Figure 5.

The gradient is taken by central differences in float64 NumPy, so any objective (named, learned,
loaded from a file) is drawn without a framework. Reference log-likelihoods, lengths and progress
are held fixed at the values given (and printed on the figure).
"""

from __future__ import annotations

import numpy as np

from .batch import PairBatch
from .objectives import Objective


def gradient_magnitude(obj: Objective, lw_range, ll_range, points: int = 121, ref=None, length: float = 1.0,
                       progress: float = 0.5, h: float = 1e-5):
    """(LW, LL, |dloss/d(lw, ll)|) on a points x points grid."""
    lw, ll = np.meshgrid(np.linspace(*lw_range, points), np.linspace(*ll_range, points), indexing="xy")
    lw, ll = lw.ravel(), ll.ravel()
    ref_value = 0.5 * (lw_range[0] + lw_range[1]) if ref is None else ref
    fixed = dict(
        ref_logp_chosen=np.full_like(lw, ref_value), ref_logp_rejected=np.full_like(lw, ref_value),
        len_chosen=np.full_like(lw, length), len_rejected=np.full_like(lw, length), progress=progress,
    )

    def loss(a, b):
        return np.asarray(obj(PairBatch(a, b, **fixed)), dtype=np.float64)

    d_lw = (loss(lw + h, ll) - loss(lw - h, ll)) / (2 * h)
    d_ll = (loss(lw, ll + h) - loss(lw, ll - h)) / (2 * h)
    mag = np.hypot(d_lw, d_ll).reshape(points, points)
    return lw.reshape(points, points), ll.reshape(points, points), mag


def plot_landscapes(objectives: dict[str, Objective], path, lw_range=(-14.0, -8.0), ll_range=None, points: int = 121,
                    ref=None, length: float = 1.0, progress: float = 0.5, log_scale: bool = False, pairs=None):
    """One panel per objective; writes a PNG to ``path``. ``pairs`` = (lw, ll) arrays: data points
    drawn on every panel (e.g. the training pairs)."""
    from matplotlib.colors import LogNorm

    from .plots import pyplot, save

    plt = pyplot()

    ll_range = lw_range if ll_range is None else ll_range
    n = len(objectives)
    cols = min(n, 2 if n == 4 else 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.0 * rows), squeeze=False)
    for ax, (title, obj) in zip(axes.ravel(), objectives.items()):
        lw, ll, mag = gradient_magnitude(obj, lw_range, ll_range, points, ref, length, progress)
        norm = LogNorm(vmin=max(mag.min(), mag.max() * 1e-6, 1e-300), vmax=max(mag.max(), 1e-300)) if log_scale else None
        im = ax.pcolormesh(lw, ll, mag, shading="auto", cmap="viridis", norm=norm)
        ax.plot(lw_range, lw_range, color="white", lw=0.8, ls="--")
        if pairs is not None:
            ax.scatter(pairs[0], pairs[1], s=4, c="red", alpha=0.6, linewidths=0, label="pairs")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(r"$\log \pi(\tau_w)$")
        ax.set_ylabel(r"$\log \pi(\tau_l)$")
        fig.colorbar(im, ax=ax, label="|grad loss|")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    ref_txt = f"{0.5 * (lw_range[0] + lw_range[1]):g}" if ref is None else f"{ref:g}"
    fig.suptitle(f"gradient magnitude of the loss (ref log-lik {ref_txt}, length {length:g}, progress {progress:g}; "
                 "dashed: lw = ll)", fontsize=9)
    return save(fig, path, dpi=110)
