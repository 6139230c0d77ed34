"""Mean and standard error: the one definition every table and plot of the project uses.

The standard error is the sample standard deviation (ddof 1) over sqrt(n). With fewer than two values
there is none: ``None`` for a single mean (JSON null in results files), NaN in an array of means (a
plot's band is then absent), never 0.
"""

from __future__ import annotations

import math
import warnings

import numpy as np


def mean_se(values, axis: int | None = None, omit_nan: bool = False):
    """``(mean, se)`` of ``values``. ``axis`` None: over every value, as floats (se None for n < 2);
    an axis: arrays of means and standard errors along it (se NaN where n < 2). ``omit_nan``: NaN
    values do not count (n is then the number of finite values at each position)."""
    x = np.asarray(values, dtype=np.float64)
    if axis is None:
        x = x.ravel()
        if omit_nan:
            x = x[np.isfinite(x)]
        if x.size == 0:
            raise ValueError("mean_se of no values")
        if x.size < 2:
            return float(x[0]), None
        return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size))
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # positions with no value, or one: NaN, as documented
        if omit_nan:
            n = np.sum(np.isfinite(x), axis=axis)
            mean, sd = np.nanmean(x, axis=axis), np.nanstd(x, axis=axis, ddof=1)
        else:
            n = np.full(np.delete(x.shape, axis % x.ndim), x.shape[axis])
            mean, sd = x.mean(axis=axis), x.std(axis=axis, ddof=1)
        se = np.where(n >= 2, sd / np.sqrt(n), np.nan)
    return mean, se
