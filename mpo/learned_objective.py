"""Objectives with learned g, psi, phi^-1: built at a named objective, searched as one flat vector.

    obj = mpo.learned_objective("dpo", beta=0.1)            # 2S-MPO, g and phi^-1 learned, = DPO
    obj = mpo.learned_objective("orpo", learn=("psi", "phi_inv"), lam=0.1)   # 1S-MPO with g = log sigmoid
    theta = mpo.flat_params(obj)                              # what an evolution strategy perturbs
    obj2 = mpo.with_flat_params(obj, theta + noise)           # theta may be a JAX tracer (vmap, jit)

Starts: ``dpo`` (mpo_2s with g = logsigmoid, phi^-1 = log), ``orpo`` (mpo_1s with psi = log,
g = logsigmoid, phi^-1 = logit), ``cpo`` (mpo_1s with psi = alpha log, g = logsigmoid,
phi^-1 = beta log, lam = 1) and ``ta_mpo`` (its general form with psi = log, g = logsigmoid,
phi^-1 = log). Each reproduces the named objective exactly at initialisation.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError, nearest
from .learned import LearnedFunction, init_function
from .objectives import Objective

PARTS = ("g", "psi", "phi_inv")

# init name -> (objective class, {part: (named function, coefficient hyper-parameter or None)},
#               hyper-parameters passed through with their defaults)
STARTS = {
    "dpo": ("mpo_2s", {"g": ("logsigmoid", None), "phi_inv": ("log", None)}, {"beta": 0.1}),
    "orpo": ("mpo_1s", {"psi": ("log", None), "g": ("logsigmoid", None), "phi_inv": ("logit", None)}, {"lam": 0.1}),
    "cpo": ("mpo_1s", {"psi": ("log", "alpha"), "g": ("logsigmoid", None), "phi_inv": ("log", "beta")},
            {"beta": 0.1, "alpha": 1.0}),
    "ta_mpo": ("ta_mpo", {"psi": ("log", None), "g": ("logsigmoid", None), "phi_inv": ("log", None)},
               {"beta": 0.05, "gamma": 0.0, "schedule": "quadratic"}),
}


def learned_objective(init: str, learn=None, hidden: int = 126, seed: int = 0,
                      logp_norm=(0.0, 1.0), margin_norm=(0.0, 1.0), hidden_input: str = "affine",
                      **hyperparameters) -> Objective:
    """An objective of the MPO class of ``init`` whose parts ``learn`` (default: all) are learned.

    ``logp_norm`` = (shift, scale): the hidden units of psi and phi^-1 see (l - shift) / scale;
    ``margin_norm`` likewise for g. ``hidden_input``: "affine" (the units see the normalised input) or
    "squashed" (its sigmoid, the units' sum in the input's units; ``mpo.learned``).
    Other keyword arguments are the class's hyper-parameters.
    """
    if init not in STARTS:
        raise ConfigError(f"learned objectives start at {', '.join(STARTS)}, not {init!r}.{nearest(init, STARTS)}")
    cls, parts, defaults = STARTS[init]
    learn = tuple(parts) if learn is None else tuple(learn)
    if not learn:
        raise ConfigError(f"learn names no part: an objective with nothing learned has nothing to search; name some "
                          f"of {', '.join(parts)} (or leave learn out for all of them)")
    if len(set(learn)) != len(learn):
        raise ConfigError(f"learn names a part twice: {list(learn)}")
    for p in learn:
        if p not in parts:
            raise ConfigError(f"{init!r} starts {cls}, whose learnable parts are {', '.join(parts)}; not {p!r}")
    hp = {**defaults, **hyperparameters}
    unknown = set(hp) - set(defaults) - set(Objective(cls).params)
    if unknown:
        k = sorted(unknown)[0]
        raise ConfigError(f"learned objective {init!r} has no hyper-parameter {k!r}.{nearest(k, defaults)}")
    coef_keys = {key for _, key in parts.values() if key}  # these live inside the learned parts
    params = {k: v for k, v in hp.items() if k not in coef_keys}
    if init == "cpo":
        params["lam"] = 1.0  # CPO = 1S-MPO with psi = alpha log, phi^-1 = beta log and lam = 1
    for i, (part, (named, coef_key)) in enumerate(parts.items()):
        coef = float(hp[coef_key]) if coef_key else 1.0
        if part in learn:
            role = "g" if part == "g" else "logp"
            shift, scale = margin_norm if role == "g" else logp_norm
            params[part] = init_function(role, named, hidden, seed + i, float(shift), float(scale), coef, hidden_input)
        elif coef != 1.0:
            raise ConfigError(f"starting {init!r} with {coef_key}={coef} needs {part!r} learned (its coefficient lives there)")
        else:
            params[part] = named
    return Objective(cls, params)


def learned_parts(obj: Objective) -> list[str]:
    return [p for p in PARTS if isinstance(obj.params.get(p), LearnedFunction)]


def flat_params(obj: Objective) -> np.ndarray:
    """All learned parameters of ``obj`` as one float64 vector, in the order g, psi, phi_inv."""
    parts = learned_parts(obj)
    if not parts:
        raise ConfigError(f"objective {obj.name!r} has no learned part")
    return np.concatenate([obj.params[p].flat() for p in parts])


def with_flat_params(obj: Objective, theta) -> Objective:
    """``obj`` with its learned parameters replaced by the slices of ``theta`` (any array type)."""
    parts = learned_parts(obj)
    sizes = [obj.params[p].size for p in parts]
    if int(np.shape(theta)[0]) != sum(sizes):
        raise ConfigError(f"flat parameters have length {np.shape(theta)[0]}, {obj.name!r} needs {sum(sizes)}")
    new, start = dict(obj.params), 0
    for p, n in zip(parts, sizes):
        new[p] = obj.params[p].with_flat(theta[start : start + n])
        start += n
    return Objective(obj.name, new)


def named_params(obj: Objective) -> dict[str, dict[str, np.ndarray]]:
    """The learned parameters as {part: {w_in, b_in, w_out, bias, skip}}."""
    return {p: obj.params[p].named_params() for p in learned_parts(obj)}


def _check_parts():  # keeps the class table honest
    for name, (cls, parts, _) in STARTS.items():
        assert set(parts) <= set(Objective(cls).params), name


_check_parts()
