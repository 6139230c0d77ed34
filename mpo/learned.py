"""Learned monotone functions for g, psi and phi^-1 (MPO chapter, section 3.1).

Each learned function is one hidden layer of ``hidden`` units (126 in the thesis) with
non-negative kernels, its activations split equally among nine increasing functions

    x, (x)+^2, x^3, (x)+^(1/2), (x)+^(1/3), log((x)+), e^x, tanh(x), logit(clip(x)),

plus non-negative skip terms that make the named objectives reachable exactly:

    g:          a * logsigmoid(x)               (DPO's and ORPO's link)
    psi, phi^-1: b * log(p) + c * logit(p)       (SFT term, DPO's and ORPO's maps)

The thesis writes the skip terms as a log(x), b log(x), c logit(x). For g, whose input is a reward
margin in R, log(x) is read as log sigmoid(x) (the only reading that reaches DPO); psi and phi^-1
get both the log and logit skips so that both 2S-MPO (DPO) and 1S-MPO (ORPO) start exactly.

How it is fed in log space. pi(tau) underflows on trajectories, so psi and phi^-1 take the
log-likelihood l = log pi(tau) instead of pi(tau). Since l is increasing in pi, a monotone function
of l is a monotone function of pi: the class is the same. The hidden units see a normalised input
x = (l - shift) / scale (the normalisation an objective was discovered with is stored in its file,
so it transfers unchanged); the skip terms see l itself, so they stay the exact formulas. g takes
the margin directly, normalised the same way.

What the hidden units see (``hidden_input``). ``"affine"``: x = (l - shift) / scale, and the hidden
sum is added as it is, so a unit's slope in l is w_out * act' * w_in / scale; where the inputs'
scale is thousands of nats (trajectories) every hidden slope is about 1e-4 of the skips' 1, and a
search moves only the skips (docs/discovery.md). ``"squashed"``: x = sigmoid((l - shift) / scale),
in (0, 1) like the probabilities the thesis's activations were chosen for (roots, log and logit of
a clip are made for [0, 1]; the polynomials and e^x stay bounded there), and the hidden sum is
multiplied by ``scale``, so it is in the input's units and a unit's slope is w_out * act' * w_in *
sigmoid' whatever the scale. Files written before the key existed read as ``"affine"``.

Non-negativity is max(raw, 0) on the stored raw parameters: exact zeros (so ``init`` reproduces a
named objective exactly) and antithetic ES perturbations of a zero weight still differ. The
activations use floors (EPS) and caps so values and gradients stay finite in float32: the
(x)+ roots and log are floored at EPS, logit(clip(x)) clips to [EPS, 1 - EPS], and the hidden
pre-activations are clipped to [-Z_MAX, Z_MAX] with e^x capped at e^EXP_CAP, so no unit exceeds about
1e9 whatever the input (inputs far outside the normalised range saturate the hidden layer; the skip
terms stay exact).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from .errors import ConfigError, FileFormatError, nearest
from .numerics import as_float, logit_from_logp, logsigmoid, sigmoid

ACTIVATIONS = ("x", "relu_sq", "cube", "relu_sqrt", "relu_cbrt", "relu_log", "exp", "tanh", "logit_clip")
EPS = 1e-6
Z_MAX = 1e3
EXP_CAP = 20.0
SKIPS = {"g": ("logsigmoid",), "logp": ("log", "logit")}
# Which named function each skip reproduces, for ``init``.
INIT_SKIP = {"logsigmoid": "logsigmoid", "identity": None, "log": "log", "logit": "logit"}
HIDDEN_INPUTS = ("affine", "squashed")


def _activation(xp, name, z):
    if name == "x":
        return z
    if name == "relu_sq":
        return xp.maximum(z, 0.0) ** 2
    if name == "cube":
        return z**3
    if name == "relu_sqrt":
        return xp.sqrt(xp.maximum(z, EPS)) - EPS**0.5
    if name == "relu_cbrt":
        return xp.maximum(z, EPS) ** (1.0 / 3.0) - EPS ** (1.0 / 3.0)
    if name == "relu_log":
        return xp.log(xp.maximum(z, EPS))
    if name == "exp":
        return xp.exp(xp.minimum(z, EXP_CAP))
    if name == "tanh":
        return xp.tanh(z)
    if name == "logit_clip":
        c = xp.clip(z, EPS, 1.0 - EPS)
        return xp.log(c) - xp.log1p(-c)
    raise AssertionError(name)


@dataclass(frozen=True)
class LearnedFunction:
    """One learned monotone function; ``role`` is "g" (input: a margin) or "logp" (a log-likelihood).

    Parameters (raw, before the max(., 0) that makes kernels and skips non-negative):
    ``w_in``, ``b_in``, ``w_out`` of shape (hidden,), ``bias`` of shape (), ``skip`` of shape
    (number of skip terms,). They may be NumPy arrays or arrays of the caller's framework (a JAX
    tracer inside an ES population's vmap, for instance).
    """

    role: str
    w_in: Any
    b_in: Any
    w_out: Any
    bias: Any
    skip: Any
    shift: float = 0.0
    scale: float = 1.0
    init: str = field(default="", compare=False)
    hidden_input: str = "affine"  # what the hidden units see: "affine" or "squashed" (module doc)

    def __post_init__(self):
        if self.role not in SKIPS:
            raise ConfigError(f"learned function role must be 'g' or 'logp', got {self.role!r}")
        if not self.scale > 0:
            raise ConfigError(f"learned function input scale must be > 0, got {self.scale!r}")
        if self.hidden_input not in HIDDEN_INPUTS:
            raise ConfigError(f"learned function hidden_input must be one of {', '.join(HIDDEN_INPUTS)}, "
                              f"got {self.hidden_input!r}.{nearest(str(self.hidden_input), HIDDEN_INPUTS)}")
        hidden = int(np.shape(self.w_in)[0])
        if hidden % len(ACTIVATIONS):
            raise ConfigError(f"hidden units must be a multiple of {len(ACTIVATIONS)}, got {hidden}")
        shapes = {k: tuple(np.shape(getattr(self, k))) for k in ("w_in", "b_in", "w_out", "bias", "skip")}
        want = {"w_in": (hidden,), "b_in": (hidden,), "w_out": (hidden,), "bias": (), "skip": (len(SKIPS[self.role]),)}
        bad = [k for k in want if shapes[k] != want[k]]
        if bad:
            raise ConfigError(f"learned function parameter {bad[0]!r} has shape {shapes[bad[0]]}, expected {want[bad[0]]}")

    @property
    def hidden(self) -> int:
        return int(np.shape(self.w_in)[0])

    @property
    def size(self) -> int:
        return 3 * self.hidden + 1 + len(SKIPS[self.role])

    # -- evaluation ---------------------------------------------------------------------------
    def __call__(self, xp, x, squash: bool = False):
        p = {k: as_float(xp, getattr(self, k), x) for k in ("w_in", "b_in", "w_out", "bias", "skip")}
        w_in, w_out, skip = xp.maximum(p["w_in"], 0.0), xp.maximum(p["w_out"], 0.0), xp.maximum(p["skip"], 0.0)
        squashed = self.hidden_input == "squashed"
        xn = (x - self.shift) / self.scale
        if squashed:
            xn = sigmoid(xp, xn)
        z = xp.clip(xn[..., None] * w_in + p["b_in"], -Z_MAX, Z_MAX)  # (..., hidden)
        per = self.hidden // len(ACTIVATIONS)
        acts = [_activation(xp, name, z[..., i * per : (i + 1) * per]) for i, name in enumerate(ACTIVATIONS)]
        hidden = xp.sum(xp.concat(acts, axis=-1) * w_out, axis=-1)
        out = (hidden * self.scale if squashed else hidden) + p["bias"]
        if self.role == "g":
            return out + skip[0] * logsigmoid(xp, x)
        return out + skip[0] * x + skip[1] * logit_from_logp(xp, x, squash)

    # -- parameters as a flat vector (what an ES searches) and back ---------------------------
    def flat(self) -> np.ndarray:
        return np.concatenate(
            [np.ravel(np.asarray(getattr(self, k), dtype=np.float64)) for k in ("w_in", "b_in", "w_out", "bias", "skip")]
        )

    def with_flat(self, theta) -> "LearnedFunction":
        """A copy whose parameters are slices of ``theta`` (any array type; JAX tracers included)."""
        h, k = self.hidden, len(SKIPS[self.role])
        if int(np.shape(theta)[0]) != self.size:
            raise ConfigError(f"flat parameters have length {np.shape(theta)[0]}, this function needs {self.size}")
        return replace(
            self, w_in=theta[0:h], b_in=theta[h : 2 * h], w_out=theta[2 * h : 3 * h],
            bias=theta[3 * h], skip=theta[3 * h + 1 : 3 * h + 1 + k],
        )

    def named_params(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k), dtype=np.float64) for k in ("w_in", "b_in", "w_out", "bias", "skip")}

    # -- files ----------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = {k: np.asarray(v).tolist() for k, v in self.named_params().items()}
        return {
            "learned": {
                "role": self.role, "activations": list(ACTIVATIONS), "skips": list(SKIPS[self.role]),
                "input": {"shift": float(self.shift), "scale": float(self.scale)},
                "hidden_input": self.hidden_input, "init": self.init, **d,
            }
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> "LearnedFunction":
        try:
            body = d["learned"]
            if list(body.get("activations", ACTIVATIONS)) != list(ACTIVATIONS):
                raise FileFormatError(
                    f"learned function uses activations {body['activations']}, this version knows {list(ACTIVATIONS)}"
                )
            return cls(
                role=body["role"], shift=float(body["input"]["shift"]), scale=float(body["input"]["scale"]),
                init=body.get("init", ""), hidden_input=body.get("hidden_input", "affine"),
                **{k: np.asarray(body[k], dtype=np.float64) for k in ("w_in", "b_in", "w_out", "bias", "skip")},
            )
        except KeyError as e:
            raise FileFormatError(f"learned function is missing key {e.args[0]!r}") from None

    def describe(self) -> str:
        squashed = ", squashed inputs" if self.hidden_input == "squashed" else ""
        return f"learned[{self.role}, {self.hidden} units{squashed}, init={self.init or '-'}]"


def init_function(role: str, at: str, hidden: int = 126, seed: int = 0, shift: float = 0.0, scale: float = 1.0,
                  coef: float = 1.0, hidden_input: str = "affine") -> LearnedFunction:
    """A learned function equal to the named function ``at`` (times ``coef``) at initialisation.

    ``at``: for g "logsigmoid" or "identity"; for psi/phi^-1 "log" or "logit". The hidden layer's
    input weights are random (seeded), its output weights zero, so the start is exact.
    """
    allowed = {"g": ("logsigmoid", "identity"), "logp": ("log", "logit")}[role]
    if at not in allowed:
        raise ConfigError(f"a learned {role!r} function can start at {', '.join(allowed)}, not {at!r}.{nearest(at, allowed)}")
    rng = np.random.default_rng(seed)
    w_in = np.abs(rng.normal(size=hidden))
    b_in = rng.normal(size=hidden)
    w_out = np.zeros(hidden)
    skip = np.zeros(len(SKIPS[role]))
    bias = np.zeros(())
    if at == "identity":  # the hidden "x" units carry the identity exactly: w_out * (w_in * x + b)
        if hidden_input == "squashed":
            raise ConfigError("a learned g with squashed hidden inputs cannot start at the identity (its hidden "
                              "units are bounded); start it at logsigmoid, or use hidden_input 'affine'")
        w_in[0], b_in[0], w_out[0] = 1.0, 0.0, coef * scale
        bias = np.asarray(coef * shift)
    else:
        skip[SKIPS[role].index(at)] = coef
    return LearnedFunction(role, w_in, b_in, w_out, bias, skip, float(shift), float(scale), init=at,
                           hidden_input=hidden_input)
