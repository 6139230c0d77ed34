"""Every preference objective of the thesis, one definition for NumPy, JAX and PyTorch.

Each objective is a small pure function ``(xp, v, p) -> terms``: ``v`` holds the batch's arrays
(lw, ll = log pi of chosen and rejected; rw, rl = log pi_ref; nw, nl = lengths; t = progress), ``p``
the resolved hyper-parameters, and ``terms["loss"]`` is the per-pair loss to minimise: the negative
of the objective as written in the MPO chapter (Table 3, equations 10-13). Other entries of
``terms`` (an SFT part, a PO part, TA-MPO's alpha) are for logging.

Notation: Dw = lw - rw, Dl = ll - rl; |w|, |l| the lengths.

Options shared by several objectives:
* ``length_normalize`` (objectives written with summed log-likelihoods): divide every
  log-likelihood (and reference log-likelihood) by its length before the formula; needs lengths.
* ``sft_normalize`` (objectives with an SFT term: sft, cpo, orpo, mpo_1s, ta_mpo): what log-likelihood the
  SFT term sees: ``same`` as the rest of the formula (default), ``sum``, ``mean`` (per token of the
  pair) or ``batch_tokens`` (-lw_i B / sum_j |w_j|, whose batch mean is the token-mean NLL that SFT and
  TRL's CPO trainers minimise; it couples the pairs of a batch through the token count).
* ``squash_density`` (objectives with probability-domain maps, e.g. ORPO's odds): evaluate those
  maps at p = d / (1 + d), d = e^l, instead of at min(pi, e^LOGP_MAX); see ``mpo.mirror_maps``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Callable, Mapping

from .batch import PairBatch
from .errors import ConfigError, InputError, nearest
from .learned import LearnedFunction
from .links import Link
from .mirror_maps import MirrorMap
from .numerics import as_float, logit_from_logp, logsigmoid, namespace, sigmoid, stop_gradient
from .schedules import SCHEDULES, schedule_value


# ------------------------------------------------------------------------------------------------
# Hyper-parameter declarations
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Param:
    default: Any
    kind: str  # real | positive | nonneg | bool | choice | map | link
    doc: str
    choices: tuple = ()


def _real(default, doc):
    return Param(default, "real", doc)


def _pos(default, doc):
    return Param(default, "positive", doc)


def _nonneg(default, doc):
    return Param(default, "nonneg", doc)


LENGTH_NORMALIZE = Param(False, "bool", "divide log-likelihoods by their lengths first (needs lengths)")
SFT_NORMALIZE = Param(
    "same", "choice",
    "log-likelihood of the SFT term: 'same' as the rest, 'sum', 'mean' (per token of the pair), "
    "'batch_tokens' (-lw B / sum of |w| over the batch: its batch mean is the token-mean NLL of SFT/CPO trainers)",
    ("same", "sum", "mean", "batch_tokens"),
)
SQUASH = Param(False, "bool", "probability-domain maps see d/(1+d), d = e^l, not min(pi, 1 - 1e-6) (continuous actions)")


@dataclass(frozen=True)
class Spec:
    name: str
    formula: str
    source: str
    terms: Callable[[Any, SimpleNamespace, Mapping[str, Any]], dict]
    params: Mapping[str, Param]
    needs_reference: bool = False
    needs_lengths: bool = False
    needs_progress: bool = False
    two_step: bool = False  # trained after an SFT stage in the thesis (section 4.2): DPO, IPO, SimPO, R-DPO, ...
    chosen_only: bool = False  # the loss never reads the rejected log-likelihood (SFT): trainers may skip its gradient
    doc: str = ""
    display: str = ""  # the name tables show (DISPLAY_NAMES)
    length_averaged: bool = False  # its preference term always reads length-averaged log-likelihoods (SimPO)


# ------------------------------------------------------------------------------------------------
# The objectives: loss = -(objective)
# ------------------------------------------------------------------------------------------------


def _sft_logp(xp, v, p):
    """The log-likelihood the SFT term sees (``sft_normalize``)."""
    mode = p.get("sft_normalize", "same")
    if mode == "same":
        return v.lw
    if mode == "sum":
        return v.lw_sum
    if mode == "mean":
        return v.lw_sum / v.nw
    return v.lw_sum * (v.nw.shape[0] / xp.sum(v.nw))  # batch_tokens


def _sft(xp, v, p):
    sft = -_sft_logp(xp, v, p)
    return {"loss": sft, "sft": sft}


def _dpo(xp, v, p):
    margin = p["beta"] * ((v.lw - v.rw) - (v.ll - v.rl))
    return {"loss": -logsigmoid(xp, margin), "margin": margin}


def _ipo(xp, v, p):
    h = (v.lw - v.rw) - (v.ll - v.rl)
    return {"loss": (h - 1.0 / (2.0 * p["tau"])) ** 2, "margin": h}


def _cpo(xp, v, p):
    sft, po = -_sft_logp(xp, v, p), -logsigmoid(xp, p["beta"] * (v.lw - v.ll))
    return {"loss": p["alpha"] * sft + po, "sft": sft, "po": po}


def _orpo(xp, v, p):
    sq = p["squash_density"]
    ratio = logit_from_logp(xp, v.lw, sq) - logit_from_logp(xp, v.ll, sq)
    sft, po = -_sft_logp(xp, v, p), -logsigmoid(xp, ratio)
    return {"loss": sft + p["lam"] * po, "sft": sft, "po": po, "log_odds_ratio": ratio}


def _rdpo(xp, v, p):
    margin = p["beta"] * (v.lw - v.rw) - p["beta"] * (v.ll - v.rl) + p["alpha"] * v.nw - p["alpha"] * v.nl
    return {"loss": -logsigmoid(xp, margin), "margin": margin}


def _simpo(xp, v, p):
    margin = p["beta"] * v.lw / v.nw - p["beta"] * v.ll / v.nl - p["gamma"]
    return {"loss": -logsigmoid(xp, margin), "margin": margin}


def _rrhf(xp, v, p):
    rank = xp.maximum(-v.lw / v.nw + v.ll / v.nl, 0.0)
    return {"loss": -(p["lam"] * v.lw - rank), "sft": -v.lw, "po": rank}


def _slic(xp, v, p):
    hinge = xp.maximum(p["delta"] - v.lw + v.ll, 0.0)
    return {"loss": -(p["lam"] * v.lw - hinge), "sft": -v.lw, "po": hinge}


def _lpo(xp, v, p):
    return {"loss": -(p["lam"] * v.lw - v.ll)}


def _kto(xp, v, p):
    dw, dl = v.lw - v.rw, v.ll - v.rl
    if p["reference_point"] == "batch":
        # KTO's z0: a KL estimate from the micro-batch, clamped at 0 and not back-propagated.
        z0 = stop_gradient(xp.maximum(xp.mean(xp.concat([dw, dl])), 0.0))
    else:
        z0 = 0.0
    desirable = p["lambda_d"] * (1.0 - sigmoid(xp, p["beta"] * (dw - z0)))
    undesirable = p["lambda_u"] * (1.0 - sigmoid(xp, p["beta"] * (z0 - dl)))
    return {"loss": desirable + undesirable, "chosen": desirable, "rejected": undesirable}


def _fdpo(xp, v, p):
    dw, dl = v.lw - v.rw, v.ll - v.rl
    if p["divergence"] == "js":
        # f'(u) = log(2u / (1 + u)) at u = e^D is log 2 + logsigmoid(D); the log 2 cancels.
        margin = p["beta"] * (logsigmoid(xp, dw) - logsigmoid(xp, dl))
    else:  # reverse KL: f'(u) = log u + 1, which is DPO
        margin = p["beta"] * (dw - dl)
    return {"loss": -logsigmoid(xp, margin), "margin": margin}


def _mpo_2s(xp, v, p):
    u, sq = p["phi_inv"], p["squash_density"]
    margin = p["beta"] * (u(xp, v.lw, sq) - u(xp, v.rw, sq) - u(xp, v.ll, sq) + u(xp, v.rl, sq))
    return {"loss": -p["g"](xp, margin), "margin": margin}


def _mpo_1s(xp, v, p):
    u, sq = p["phi_inv"], p["squash_density"]
    sft = -p["psi"](xp, _sft_logp(xp, v, p), sq)
    po = -p["g"](xp, u(xp, v.lw, sq) - u(xp, v.ll, sq))
    return {"loss": sft + p["lam"] * po, "sft": sft, "po": po}


def _ta_mpo(xp, v, p):
    u, sq = p["phi_inv"], p["squash_density"]
    alpha = schedule_value(xp, p["schedule"], v.t)
    sft = -p["psi"](xp, _sft_logp(xp, v, p), sq)
    po = -p["g"](xp, p["beta"] * (u(xp, v.lw, sq) - u(xp, v.ll, sq)) - p["gamma"])
    return {"loss": (1.0 - alpha) * sft + alpha * po, "sft": sft, "po": po, "alpha": alpha + 0.0 * sft}


_MPO_DOC = (
    "g is a link name (logsigmoid, identity) or a learned function; psi and phi_inv are mirror-map "
    "names (log, logit, l2, tsallis, sinh, tanh, eps_negentropy; dicts such as {name: tsallis, q: 1.5}) "
    "or learned functions, all evaluated in log space."
)

SPECS: dict[str, Spec] = {
    s.name: s
    for s in [
        Spec("sft", "-lw", "supervised fine-tuning on the chosen", _sft,
             {"length_normalize": LENGTH_NORMALIZE, "sft_normalize": SFT_NORMALIZE}, chosen_only=True),
        Spec("dpo", "-log sigmoid(beta (Dw - Dl))", "Rafailov et al. 2023", _dpo,
             {"beta": _pos(0.1, "inverse temperature"), "length_normalize": LENGTH_NORMALIZE}, needs_reference=True,
             two_step=True),
        Spec("ipo", "(Dw - Dl - 1/(2 tau))^2", "Azar et al. 2024", _ipo,
             {"tau": _pos(0.1, "regularisation; the target margin is 1/(2 tau)"), "length_normalize": LENGTH_NORMALIZE},
             needs_reference=True, two_step=True),
        Spec("cpo", "-(alpha lw + log sigmoid(beta (lw - ll)))", "Xu et al. 2024", _cpo,
             {"beta": _pos(0.1, "inverse temperature"), "alpha": _nonneg(1.0, "weight of the SFT term"),
              "length_normalize": LENGTH_NORMALIZE, "sft_normalize": SFT_NORMALIZE}),
        Spec("orpo", "-(lw + lam log sigmoid(logodds(lw) - logodds(ll))), logodds(x) = x - log(1 - e^x)",
             "Hong et al. 2024", _orpo,
             {"lam": _nonneg(0.1, "weight of the odds-ratio term"), "length_normalize": LENGTH_NORMALIZE,
              "sft_normalize": SFT_NORMALIZE, "squash_density": SQUASH}),
        Spec("rdpo", "-log sigmoid(beta Dw - beta Dl + alpha |w| - alpha |l|)", "Park et al. 2024", _rdpo,
             {"beta": _pos(0.1, "inverse temperature"),
              "alpha": _real(-0.01, "length term, sign as in the thesis: alpha < 0 penalises a longer chosen")},
             needs_reference=True, needs_lengths=True, two_step=True),
        Spec("simpo", "-log sigmoid(beta lw/|w| - beta ll/|l| - gamma)", "Meng et al. 2024", _simpo,
             {"beta": _pos(2.0, "inverse temperature"), "gamma": _real(1.0, "target reward margin")},
             needs_lengths=True, two_step=True),
        Spec("rrhf", "-(lam lw - max(0, -lw/|w| + ll/|l|))", "Yuan et al. 2023", _rrhf,
             {"lam": _nonneg(1.0, "weight of the SFT term")}, needs_lengths=True),
        Spec("slic", "-(lam lw - max(0, delta - lw + ll))", "SLiC-HF, Zhao et al. 2023", _slic,
             {"lam": _nonneg(0.1, "weight of the SFT term"), "delta": _real(1.0, "hinge margin"),
              "length_normalize": LENGTH_NORMALIZE}),
        Spec("lpo", "-(lam lw - ll)", "Linear Preference Optimization (MPO chapter, section 4.2)", _lpo,
             {"lam": _nonneg(1.0, "weight of the chosen log-likelihood"), "length_normalize": LENGTH_NORMALIZE}),
        Spec("kto", "lambda_d (1 - sigmoid(beta (Dw - z0))) + lambda_u (1 - sigmoid(beta (z0 - Dl)))",
             "Ethayarajh et al. 2024, paired form", _kto,
             {"beta": _pos(0.1, "inverse temperature"), "lambda_d": _nonneg(1.0, "weight of the chosen (desirable)"),
              "lambda_u": _nonneg(1.0, "weight of the rejected (undesirable)"),
              "reference_point": Param("batch", "choice", "z0: 'batch' KL estimate or 'zero'", ("batch", "zero")),
              "length_normalize": LENGTH_NORMALIZE},
             needs_reference=True, two_step=True,
             doc="Paired form: the chosen of each pair is KTO's desirable example and the rejected its "
                 "undesirable one, each with its own value term. KTO's reference point z0 is its micro-batch "
                 "KL estimate; a paired dataset has no mismatched completions, so z0 is the mean log-ratio "
                 "Dw, Dl over the batch's 2B completions, clamped at 0 and not back-propagated "
                 "(reference_point='zero' sets z0 = 0). The per-pair losses of one batch are therefore "
                 "coupled through z0, as in KTO."),
        Spec("fdpo", "-log sigmoid(beta (f'(e^Dw) - f'(e^Dl))), Jensen-Shannon: f'(u) = log(2u/(1+u))",
             "f-DPO, Wang et al. 2023", _fdpo,
             {"beta": _pos(0.1, "inverse temperature"),
              "divergence": Param("js", "choice", "f-divergence: 'js' or 'reverse_kl' (= DPO)", ("js", "reverse_kl")),
              "length_normalize": LENGTH_NORMALIZE},
             needs_reference=True, two_step=True,
             doc="f-DPO is pairwise by construction; with the Jensen-Shannon divergence f'(e^D) = log 2 + "
                 "logsigmoid(D), computed in log space."),
        Spec("mpo_2s", "-g(beta (u(lw) - u(rw) - u(ll) + u(rl))), u = phi_inv in log space (eq. 10)",
             "two-step MPO", _mpo_2s,
             {"beta": _pos(0.1, "inverse temperature"), "g": Param("logsigmoid", "link", "increasing link"),
              "phi_inv": Param("log", "map", "inverse omega-potential"), "length_normalize": LENGTH_NORMALIZE,
              "squash_density": SQUASH},
             needs_reference=True, two_step=True, doc=_MPO_DOC),
        Spec("mpo_1s", "-(psi(lw) + lam g(u(lw) - u(ll))) (eq. 11)", "one-step MPO", _mpo_1s,
             {"lam": _nonneg(0.1, "weight of the preference term"), "psi": Param("log", "map", "SFT potential"),
              "g": Param("logsigmoid", "link", "increasing link"), "phi_inv": Param("logit", "map", "inverse omega-potential"),
              "length_normalize": LENGTH_NORMALIZE, "sft_normalize": SFT_NORMALIZE, "squash_density": SQUASH},
             doc=_MPO_DOC),
        Spec("ta_mpo", "-((1 - a(t)) psi(lw) + a(t) g(beta (u(lw) - u(ll)) - gamma)) (eqs. 12-13)",
             "temporally-aware MPO", _ta_mpo,
             {"beta": _pos(0.05, "inverse temperature"), "gamma": _real(0.0, "target margin"),
              "schedule": Param("quadratic", "choice", "a(t): linear t, quadratic t^2, sigmoid sigmoid(20(t-0.75))",
                                tuple(SCHEDULES)),
              "psi": Param("log", "map", "SFT potential"), "g": Param("logsigmoid", "link", "increasing link"),
              "phi_inv": Param("log", "map", "inverse omega-potential"), "length_normalize": LENGTH_NORMALIZE,
              "sft_normalize": SFT_NORMALIZE, "squash_density": SQUASH},
             needs_progress=True,
             doc="With the defaults this is equation 13: -((1 - a(t)) lw + a(t) log sigmoid(beta (lw - ll) - gamma)), "
                 "t = batch.progress. " + _MPO_DOC),
    ]
}

# What tables call each objective, and which always read length-averaged log-likelihoods (SimPO); set on
# the specs here, in one place, rather than in each table's code.
DISPLAY_NAMES = {"sft": "SFT", "dpo": "DPO", "ipo": "IPO", "cpo": "CPO", "orpo": "ORPO", "rdpo": "R-DPO",
                 "simpo": "SimPO", "rrhf": "RRHF", "slic": "SLiC", "lpo": "LPO", "kto": "KTO", "fdpo": "f-DPO",
                 "mpo_2s": "MPO (two-step)", "mpo_1s": "MPO (one-step)", "ta_mpo": "TA-MPO"}
LENGTH_AVERAGED = ("simpo",)
SPECS = {name: dataclasses.replace(s, display=DISPLAY_NAMES.get(name, name), length_averaged=name in LENGTH_AVERAGED)
         for name, s in SPECS.items()}


# ------------------------------------------------------------------------------------------------
# Resolving hyper-parameters
# ------------------------------------------------------------------------------------------------


def _transform(kind: str, value, where: str):
    """A link or mirror map from a name, a dict or an instance."""
    if isinstance(value, (MirrorMap, Link, LearnedFunction)):
        obj = value
    elif isinstance(value, str):
        obj = Link(value) if kind == "link" else MirrorMap(value)
    elif isinstance(value, Mapping) and "learned" in value:
        obj = LearnedFunction.from_dict(value)
    elif isinstance(value, Mapping) and "name" in value:
        rest = {k: v for k, v in value.items() if k != "name"}
        obj = Link(value["name"]) if kind == "link" and not rest else MirrorMap(value["name"], rest)
    else:
        raise ConfigError(f"{where}: expected a name, a {{name: ..., <params>}} dict or a learned function, got {value!r}")
    want_role = "g" if kind == "link" else "logp"
    if isinstance(obj, LearnedFunction) and obj.role != want_role:
        raise ConfigError(f"{where}: a learned function with role {obj.role!r} cannot be used here (needs {want_role!r})")
    if kind == "link" and isinstance(obj, MirrorMap):
        raise ConfigError(f"{where}: {obj.name!r} is a mirror map; g takes a link (logsigmoid, identity)")
    return obj


def _resolve(spec: Spec, given: Mapping[str, Any]) -> dict:
    unknown = [k for k in given if k not in spec.params]
    if unknown:
        k = unknown[0]
        raise ConfigError(
            f"objective {spec.name!r} has no hyper-parameter {k!r}; it takes {', '.join(spec.params) or 'none'}."
            f"{nearest(k, spec.params)}"
        )
    out = {}
    for k, decl in spec.params.items():
        v = given.get(k, decl.default)
        where = f"objective {spec.name!r}, hyper-parameter {k!r}"
        if decl.kind in ("link", "map"):
            out[k] = _transform(decl.kind, v, where)
        elif decl.kind == "bool":
            if not isinstance(v, bool):
                raise ConfigError(f"{where}: expected true or false, got {v!r}")
            out[k] = v
        elif decl.kind == "choice":
            if v not in decl.choices:
                raise ConfigError(f"{where}: expected one of {', '.join(decl.choices)}, got {v!r}.{nearest(str(v), decl.choices)}")
            out[k] = v
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{where}: expected a finite number, got {v!r}")
            if decl.kind == "positive" and not v > 0:
                raise ConfigError(f"{where}: must be > 0, got {v!r}")
            if decl.kind == "nonneg" and not v >= 0:
                raise ConfigError(f"{where}: must be >= 0, got {v!r}")
            out[k] = float(v)
    return out


def _plain(v):
    return v.to_dict() if hasattr(v, "to_dict") else v


# ------------------------------------------------------------------------------------------------
# The public object
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Objective:
    """A preference objective with resolved hyper-parameters; call it on a ``PairBatch``."""

    name: str
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.name not in SPECS:
            raise ConfigError(f"unknown objective {self.name!r}; known: {', '.join(SPECS)}.{nearest(self.name, SPECS)}")
        if not isinstance(self.params, Mapping):
            raise ConfigError(f"objective {self.name!r}: params must be a mapping of hyper-parameter names to values "
                              f"(e.g. {{'beta': 0.1}}), got {self.params!r}")
        object.__setattr__(self, "params", _resolve(SPECS[self.name], self.params))

    @property
    def spec(self) -> Spec:
        return SPECS[self.name]

    @property
    def needs_reference(self) -> bool:
        return self.spec.needs_reference

    @property
    def needs_lengths(self) -> bool:
        return (self.spec.needs_lengths or bool(self.params.get("length_normalize", False))
                or self.params.get("sft_normalize") in ("mean", "batch_tokens"))

    @property
    def two_step(self) -> bool:
        """Trained after an SFT stage (the thesis's protocol for DPO, IPO, SimPO, R-DPO; every objective
        with a reference, whose reference is then the SFT model)."""
        return self.spec.two_step

    @property
    def needs_progress(self) -> bool:
        return self.spec.needs_progress

    @property
    def display_name(self) -> str:
        """What tables call it (``DPO``, ``SimPO``, ``TA-MPO``)."""
        return self.spec.display

    @property
    def length_normalizes(self) -> bool:
        """Whether its preference term reads length-averaged log-likelihoods (SimPO always; others when
        ``length_normalize`` is set): what a trainer's logged rewards should be averaged like."""
        return self.spec.length_averaged or bool(self.params.get("length_normalize", False))

    @property
    def beta(self) -> float | None:
        """Its inverse temperature ``beta``, the scale of a trainer's implicit rewards; None without one."""
        b = self.params.get("beta")
        return None if b is None else float(b)

    @property
    def chosen_only(self) -> bool:
        """The loss reads the chosen log-likelihood alone (SFT): the rejected one needs no gradient."""
        return self.spec.chosen_only

    def __call__(self, batch: PairBatch):
        """Per-pair loss to minimise, shape (B,), in the inputs' array type."""
        return self.terms(batch)["loss"]

    def terms(self, batch: PairBatch) -> dict:
        """The loss and its named parts (SFT term, PO term, alpha, margin), each per pair."""
        xp, v = self._inputs(batch)
        return self.spec.terms(xp, v, self.params)

    def _inputs(self, batch: PairBatch):
        if not isinstance(batch, PairBatch):
            raise InputError(f"objective {self.name!r} takes an mpo.PairBatch, got {type(batch).__name__}")
        lw, ll = batch.logp_chosen, batch.logp_rejected
        if lw is None or ll is None:
            raise InputError("PairBatch needs logp_chosen and logp_rejected")
        xp = namespace(lw, ll)
        if tuple(lw.shape) != tuple(ll.shape):
            raise InputError(f"logp_chosen has shape {tuple(lw.shape)} but logp_rejected {tuple(ll.shape)}")
        v = SimpleNamespace(lw=lw, ll=ll, lw_sum=lw, rw=None, rl=None, nw=None, nl=None, t=None)
        if self.needs_reference:
            if batch.ref_logp_chosen is None or batch.ref_logp_rejected is None:
                raise InputError(
                    f"objective {self.name!r} needs reference log-likelihoods: pass ref_logp_chosen and "
                    "ref_logp_rejected to PairBatch (or choose a reference-free objective)"
                )
            v.rw, v.rl = as_float(xp, batch.ref_logp_chosen, lw), as_float(xp, batch.ref_logp_rejected, lw)
        if self.needs_lengths:
            if batch.len_chosen is None or batch.len_rejected is None:
                why = ("its formula" if self.spec.needs_lengths else "length_normalize=True"
                       if self.params.get("length_normalize") else f"sft_normalize={self.params['sft_normalize']!r}")
                raise InputError(
                    f"objective {self.name!r} needs lengths ({why}): pass len_chosen and len_rejected "
                    "(tokens or steps) to PairBatch"
                )
            v.nw, v.nl = as_float(xp, batch.len_chosen, lw), as_float(xp, batch.len_rejected, lw)
        if self.needs_progress:
            if batch.progress is None:
                raise InputError(
                    f"objective {self.name!r} is temporally aware: pass progress (training fraction in [0, 1]) to PairBatch"
                )
            v.t = as_float(xp, batch.progress, lw)
        if self.params.get("length_normalize"):
            v.lw, v.ll = v.lw / v.nw, v.ll / v.nl
            if v.rw is not None:
                v.rw, v.rl = v.rw / v.nw, v.rl / v.nl
        return xp, v

    # -- description and files --------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"name": self.name, "params": {k: _plain(v) for k, v in self.params.items()}}

    def describe(self) -> str:
        args = ", ".join(f"{k}={v.describe() if hasattr(v, 'describe') else v!r}" for k, v in self.params.items())
        return f"{self.name}({args})"

    def __repr__(self) -> str:
        return f"Objective({self.describe()})"

    def replace(self, **params) -> "Objective":
        """A copy with some hyper-parameters changed."""
        return Objective(self.name, {**self.params, **params})


def objective(name: str, **hyperparameters) -> Objective:
    """The objective ``name`` with the given hyper-parameters (the rest at their defaults)."""
    return Objective(name, hyperparameters)


def objective_from_dict(d: Mapping) -> Objective:
    if not isinstance(d, Mapping) or "name" not in d:
        raise ConfigError(f"an objective dict needs a 'name' (and optional 'params'), got {d!r}")
    extra = set(d) - {"name", "params"}
    if extra:
        raise ConfigError(f"objective dict has unknown key {sorted(extra)[0]!r}; expected 'name' and 'params'")
    params = d.get("params")
    return Objective(d["name"], {} if params is None else params)


def list_objectives() -> list[str]:
    return list(SPECS)
