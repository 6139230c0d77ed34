"""TA-MPO's schedules alpha(t): the weight moved from SFT to preference optimisation (section 4.3).

(1) linear alpha(t) = t, (2) quadratic alpha(t) = t^2, (3) sigmoid alpha(t) = sigmoid(20 (t - 0.75)).
t is the fraction of training done, clipped to [0, 1].
"""

from __future__ import annotations

from .numerics import sigmoid

SCHEDULES = {
    "linear": ("alpha(t) = t", lambda xp, t: t),
    "quadratic": ("alpha(t) = t^2", lambda xp, t: t * t),
    "sigmoid": ("alpha(t) = sigmoid(20 (t - 0.75))", lambda xp, t: sigmoid(xp, 20.0 * (t - 0.75))),
}


def schedule_value(xp, name: str, t):
    """alpha(t) for the named schedule; t an array of the caller's framework."""
    return SCHEDULES[name][1](xp, xp.clip(t, 0.0, 1.0))
