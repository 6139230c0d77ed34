"""Independent float64 check of every objective against its formula in the specification.

Each reference below is written from the specification alone, in the most direct textbook way
(probability domain where that is how the formula is written: p = exp(l), odds = p / (1 - p),
artanh(2p - 1), ...), and never from the implementation under ``mpo/``. Inputs are drawn where these
direct formulas are themselves accurate in float64, and library and reference must agree to
1e-10 relative + 1e-10 absolute (``|got - ref| <= 1e-10 + 1e-10 |ref|``).

Tests are parametrised by objective name (and a short tag for the hyper-parameter draw), so a
failure names the objective; the message names the hyper-parameters and the worst pair's inputs.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

import mpo

B = 48
RTOL = 1e-10
ATOL = 1e-10
N_DRAWS = 4
SEED = 20240611

FULL = (-30.0, -0.05)      # log-likelihood range where the direct formulas are accurate
NARROW = (-10.0, -0.05)    # for artanh(2p - 1) and Tsallis with q < 1 (p^(q-1) large for small p)

MAP_NAMES = ("log", "logit", "l2", "tsallis", "sinh", "tanh", "eps_negentropy")
MAP_DEFAULTS = {"tsallis": {"q": 2.0}, "sinh": {"b": 1.0}, "eps_negentropy": {"eps": 0.01}}
LINKS = ("logsigmoid", "identity")
SCHEDULES = ("linear", "quadratic", "sigmoid")

# Objectives listing ``length_normalize`` among their hyper-parameters (``mpo objectives --json``);
# test_length_normalize_list_is_complete checks this against the CLI.
LENGTH_NORMALIZED = ("sft", "dpo", "ipo", "cpo", "orpo", "slic", "lpo", "kto", "fdpo", "mpo_2s", "mpo_1s",
                     "ta_mpo")


# --------------------------------------------------------------------------------------------------
# Direct float64 references
# --------------------------------------------------------------------------------------------------

def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def logsigmoid(x):
    return np.log(sigmoid(x))


def link(name):
    return {"logsigmoid": logsigmoid, "identity": lambda x: x}[name]


def map_spec(spec):
    """(name, params) of a mirror map given by name or dict, with the documented defaults."""
    if isinstance(spec, str):
        return spec, dict(MAP_DEFAULTS.get(spec, {}))
    spec = dict(spec)
    name = spec.pop("name")
    params = dict(MAP_DEFAULTS.get(name, {}))
    params.update(spec)
    return name, params


def mirror(spec, p):
    """The mirror map u(p) of a probability p in (0, 1), as the specification writes it."""
    name, prm = map_spec(spec)
    if name == "log":
        return np.log(p)
    if name == "logit":
        return np.log(p / (1.0 - p))
    if name == "l2":
        return p
    if name == "tsallis":
        q = prm["q"]
        return q / (q - 1.0) * p ** (q - 1.0)
    if name == "sinh":
        return np.arcsinh(p / prm["b"])
    if name == "tanh":
        return np.arctanh(2.0 * p - 1.0)
    if name == "eps_negentropy":
        return np.log(p + prm["eps"]) + 1.0
    raise AssertionError(f"unknown mirror map {name!r}")


def schedule(name, t):
    t = np.asarray(t, dtype=np.float64)
    if name == "linear":
        return t
    if name == "quadratic":
        return t ** 2
    if name == "sigmoid":
        return sigmoid(20.0 * (t - 0.75))
    raise AssertionError(f"unknown schedule {name!r}")


def ref_sft(X, hp):
    return -X["lw"]


def ref_dpo(X, hp):
    dw, dl = X["lw"] - X["rw"], X["ll"] - X["rl"]
    return -logsigmoid(hp["beta"] * (dw - dl))


def ref_ipo(X, hp):
    dw, dl = X["lw"] - X["rw"], X["ll"] - X["rl"]
    return (dw - dl - 1.0 / (2.0 * hp["tau"])) ** 2


def ref_cpo(X, hp):
    return -(hp["alpha"] * X["lw"] + logsigmoid(hp["beta"] * (X["lw"] - X["ll"])))


def ref_orpo(X, hp):
    pw, pl = np.exp(X["lw"]), np.exp(X["ll"])
    log_odds_w = np.log(pw / (1.0 - pw))
    log_odds_l = np.log(pl / (1.0 - pl))
    return -(X["lw"] + hp["lam"] * logsigmoid(log_odds_w - log_odds_l))


def ref_rdpo(X, hp):
    dw, dl = X["lw"] - X["rw"], X["ll"] - X["rl"]
    b, a = hp["beta"], hp["alpha"]
    return -logsigmoid(b * dw - b * dl + a * X["nw"] - a * X["nl"])


def ref_simpo(X, hp):
    b = hp["beta"]
    return -logsigmoid(b * X["lw"] / X["nw"] - b * X["ll"] / X["nl"] - hp["gamma"])


def ref_rrhf(X, hp):
    return -(hp["lam"] * X["lw"] - np.maximum(0.0, -X["lw"] / X["nw"] + X["ll"] / X["nl"]))


def ref_slic(X, hp):
    return -(hp["lam"] * X["lw"] - np.maximum(0.0, hp["delta"] - X["lw"] + X["ll"]))


def ref_lpo(X, hp):
    return -(hp["lam"] * X["lw"] - X["ll"])


def ref_kto(X, hp):
    dw, dl = X["lw"] - X["rw"], X["ll"] - X["rl"]
    if hp["reference_point"] == "zero":
        z0 = 0.0
    else:
        z0 = max(0.0, float(np.mean(np.concatenate([dw, dl]))))
    b = hp["beta"]
    return hp["lambda_d"] * (1.0 - sigmoid(b * (dw - z0))) + hp["lambda_u"] * (1.0 - sigmoid(b * (z0 - dl)))


def ref_fdpo(X, hp):
    dw, dl = X["lw"] - X["rw"], X["ll"] - X["rl"]
    uw, ul = np.exp(dw), np.exp(dl)
    if hp["divergence"] == "js":
        fp = lambda u: np.log(2.0 * u / (1.0 + u))  # noqa: E731
    elif hp["divergence"] == "reverse_kl":
        fp = lambda u: np.log(u) + 1.0  # noqa: E731
    else:
        raise AssertionError(hp["divergence"])
    return -logsigmoid(hp["beta"] * (fp(uw) - fp(ul)))


def ref_mpo_2s(X, hp):
    u = lambda l: mirror(hp["phi_inv"], np.exp(l))  # noqa: E731
    arg = hp["beta"] * (u(X["lw"]) - u(X["rw"]) - u(X["ll"]) + u(X["rl"]))
    return -link(hp["g"])(arg)


def ref_mpo_1s(X, hp):
    pw, pl = np.exp(X["lw"]), np.exp(X["ll"])
    return -(mirror(hp["psi"], pw) + hp["lam"] * link(hp["g"])(mirror(hp["phi_inv"], pw) - mirror(hp["phi_inv"], pl)))


def ref_ta_mpo(X, hp):
    a = schedule(hp["schedule"], X["t"])
    pw, pl = np.exp(X["lw"]), np.exp(X["ll"])
    inner = hp["beta"] * (mirror(hp["phi_inv"], pw) - mirror(hp["phi_inv"], pl)) - hp["gamma"]
    return -((1.0 - a) * mirror(hp["psi"], pw) + a * link(hp["g"])(inner))


def ref_ta_mpo_eq13(X, hp):
    """Equation 13 exactly as written (default psi = log, g = logsigmoid, phi_inv = log)."""
    a = schedule(hp["schedule"], X["t"])
    return -((1.0 - a) * X["lw"] + a * logsigmoid(hp["beta"] * (X["lw"] - X["ll"]) - hp["gamma"]))


REFS = {
    "sft": ref_sft, "dpo": ref_dpo, "ipo": ref_ipo, "cpo": ref_cpo, "orpo": ref_orpo, "rdpo": ref_rdpo,
    "simpo": ref_simpo, "rrhf": ref_rrhf, "slic": ref_slic, "lpo": ref_lpo, "kto": ref_kto, "fdpo": ref_fdpo,
    "mpo_2s": ref_mpo_2s, "mpo_1s": ref_mpo_1s, "ta_mpo": ref_ta_mpo,
}

# Full hyper-parameter sets for the references, filled from the spec's documented defaults when a
# case leaves a parameter out (see test_documented_defaults for the check that those are the defaults).
SPEC_DEFAULTS = {
    "sft": {}, "dpo": {"beta": 0.1}, "ipo": {"tau": 0.1}, "cpo": {"beta": 0.1, "alpha": 1.0},
    "orpo": {"lam": 0.1}, "rdpo": {"beta": 0.1, "alpha": -0.01}, "simpo": {"beta": 2.0, "gamma": 1.0},
    "rrhf": {"lam": 1.0}, "slic": {"lam": 0.1, "delta": 1.0}, "lpo": {"lam": 1.0},
    "kto": {"beta": 0.1, "lambda_d": 1.0, "lambda_u": 1.0, "reference_point": "batch"},
    "fdpo": {"beta": 0.1, "divergence": "js"},
    "mpo_2s": {"beta": 0.1, "g": "logsigmoid", "phi_inv": "log"},
    "mpo_1s": {"lam": 0.1, "psi": "log", "g": "logsigmoid", "phi_inv": "logit"},
    "ta_mpo": {"beta": 0.05, "gamma": 0.0, "schedule": "quadratic", "psi": "log", "g": "logsigmoid",
               "phi_inv": "log"},
}


# --------------------------------------------------------------------------------------------------
# Inputs and comparison
# --------------------------------------------------------------------------------------------------

def draw_inputs(rng, lo_hi=FULL, ref_lo_hi=None, n=B):
    lo, hi = lo_hi
    rlo, rhi = ref_lo_hi if ref_lo_hi is not None else lo_hi
    t = rng.uniform(0.0, 1.0, n)
    t[0], t[1], t[2] = 0.0, 1.0, 0.75
    return {
        "lw": rng.uniform(lo, hi, n), "ll": rng.uniform(lo, hi, n),
        "rw": rng.uniform(rlo, rhi, n), "rl": rng.uniform(rlo, rhi, n),
        "nw": rng.integers(1, 41, n).astype(np.float64), "nl": rng.integers(1, 41, n).astype(np.float64),
        "t": t,
    }


def normalized(X):
    """Every log-likelihood and reference log-likelihood divided by its length."""
    Y = dict(X)
    Y["lw"], Y["rw"] = X["lw"] / X["nw"], X["rw"] / X["nw"]
    Y["ll"], Y["rl"] = X["ll"] / X["nl"], X["rl"] / X["nl"]
    return Y


def make_batch(X, progress=None):
    return mpo.PairBatch(X["lw"].copy(), X["ll"].copy(), X["rw"].copy(), X["rl"].copy(),
                         X["nw"].copy(), X["nl"].copy(), X["t"].copy() if progress is None else progress)


def assert_matches(label, hp, X, got, ref):
    n = X["lw"].shape[0]
    assert np.all(np.isfinite(ref)), f"{label}: reference not finite (test bug) for {hp}"
    assert isinstance(got, np.ndarray), f"{label}: expected a numpy array, got {type(got)}"
    assert got.shape == (n,), f"{label}: shape {got.shape}, expected {(n,)}"
    assert got.dtype == np.float64, f"{label}: dtype {got.dtype}, expected float64"
    err = np.abs(got - ref) / (ATOL + RTOL * np.abs(ref))
    err = np.where(np.isnan(err), np.inf, err)
    if np.any(err > 1.0):
        i = int(np.argmax(err))
        inputs = {k: (float(v[i]) if np.ndim(v) else float(v)) for k, v in X.items()}
        pytest.fail(
            f"{label} {hp}: {int(np.sum(err > 1.0))}/{n} pairs disagree; worst pair {i}: "
            f"inputs {inputs}: library {got[i]!r}, reference {ref[i]!r}, diff {got[i] - ref[i]!r}"
        )


def case_rng(tag):
    return np.random.default_rng([SEED, zlib.crc32(tag.encode())])


def fmt(spec):
    if isinstance(spec, str):
        return spec
    s = dict(spec)
    name = s.pop("name")
    return name + "(" + ",".join(f"{k}={v:.3g}" for k, v in s.items()) + ")"


# --------------------------------------------------------------------------------------------------
# Hyper-parameter draws
# --------------------------------------------------------------------------------------------------

def draw_map(rng, name):
    """A mirror map with random parameters, as a dict; its safe input range."""
    if name == "tsallis":
        q = float(rng.uniform(1.2, 3.0)) if rng.uniform() < 0.6 else float(rng.uniform(0.3, 0.8))
        return {"name": "tsallis", "q": q}, (FULL if q > 1 else NARROW)
    if name == "sinh":
        return {"name": "sinh", "b": float(rng.uniform(0.05, 3.0))}, FULL
    if name == "eps_negentropy":
        return {"name": "eps_negentropy", "eps": float(rng.uniform(1e-3, 0.5))}, FULL
    return {"name": name}, (NARROW if name == "tanh" else FULL)


def map_range(spec):
    name, prm = map_spec(spec)
    if name == "tanh" or (name == "tsallis" and prm["q"] < 1):
        return NARROW
    return FULL


def narrowest(*ranges):
    return NARROW if NARROW in ranges else FULL


def simple_draws(name, rng):
    """N_DRAWS hyper-parameter dicts for the objectives without mirror maps."""
    out = []
    for _ in range(N_DRAWS):
        u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
        hp = {
            "sft": lambda: {},
            "dpo": lambda: {"beta": u(0.01, 3.0)},
            "ipo": lambda: {"tau": u(0.05, 2.0)},
            "cpo": lambda: {"beta": u(0.01, 3.0), "alpha": u(0.05, 2.0)},
            "orpo": lambda: {"lam": u(0.01, 2.0)},
            "rdpo": lambda: {"beta": u(0.01, 3.0), "alpha": u(-0.2, 0.2)},
            "simpo": lambda: {"beta": u(0.1, 5.0), "gamma": u(0.0, 3.0)},
            "rrhf": lambda: {"lam": u(0.05, 3.0)},
            "slic": lambda: {"lam": u(0.01, 2.0), "delta": u(0.1, 5.0)},
            "lpo": lambda: {"lam": u(0.05, 3.0)},
        }[name]()
        out.append(hp)
    return out


def build_cases(length_normalize):
    """(id, name, hyper-parameters passed to the library, reference hyper-parameters, input spec)."""
    cases = []
    ln = {"length_normalize": True} if length_normalize else {}
    names = [n for n in REFS if (n in LENGTH_NORMALIZED or not length_normalize)]
    for name in names:
        tag = f"{name}-ln{int(length_normalize)}"
        rng = case_rng(tag)
        if name in ("sft", "dpo", "ipo", "cpo", "orpo", "rdpo", "simpo", "rrhf", "slic", "lpo"):
            for k, hp in enumerate(simple_draws(name, rng)):
                cases.append((f"{name}-{k}", name, {**hp, **ln}, hp, {"range": FULL}))
        elif name == "kto":
            for k in range(N_DRAWS):
                for rp in ("batch", "zero"):
                    for shift in ("mixed", "positive", "negative"):
                        hp = {"beta": float(rng.uniform(0.01, 3.0)), "lambda_d": float(rng.uniform(0.1, 3.0)),
                              "lambda_u": float(rng.uniform(0.1, 3.0)), "reference_point": rp}
                        cases.append((f"kto-{rp}-{shift}-{k}", name, {**hp, **ln}, hp, {"kto_shift": shift}))
        elif name == "fdpo":
            for k in range(N_DRAWS):
                for div in ("js", "reverse_kl"):
                    hp = {"beta": float(rng.uniform(0.01, 3.0)), "divergence": div}
                    cases.append((f"fdpo-{div}-{k}", name, {**hp, **ln}, hp, {"range": FULL}))
        elif name == "mpo_2s":
            for m in MAP_NAMES:
                for g in LINKS:
                    for form in ("str", "dict"):
                        if form == "str":
                            spec, rg = m, map_range(m)
                        else:
                            spec, rg = draw_map(rng, m)
                        hp = {"beta": float(rng.uniform(0.01, 3.0)), "g": g, "phi_inv": spec}
                        cases.append((f"mpo_2s-phi_inv={fmt(spec)}-g={g}", name, {**hp, **ln}, hp, {"range": rg}))
        elif name == "mpo_1s":
            # psi = "log" is exactly log p; phi_inv enters only through a difference.
            for m in MAP_NAMES:
                for g in LINKS:
                    spec, rg = draw_map(rng, m)
                    hp = {"lam": float(rng.uniform(0.01, 3.0)), "psi": "log", "g": g, "phi_inv": spec}
                    cases.append((f"mpo_1s-phi_inv={fmt(spec)}-g={g}", name, {**hp, **ln}, hp, {"range": rg}))
        elif name == "ta_mpo":
            for s in SCHEDULES:
                for k in range(2):
                    hp = {"beta": float(rng.uniform(0.01, 3.0)), "gamma": float(rng.uniform(0.0, 2.0)),
                          "schedule": s}
                    full = {**SPEC_DEFAULTS["ta_mpo"], **hp}
                    cases.append((f"ta_mpo-eq13-{s}-{k}", name, {**hp, **ln}, full, {"range": FULL, "eq13": True}))
            for m in MAP_NAMES:
                for g in LINKS:
                    s = SCHEDULES[int(rng.integers(0, 3))]
                    spec, rg = draw_map(rng, m)
                    hp = {"beta": float(rng.uniform(0.01, 3.0)), "gamma": float(rng.uniform(0.0, 2.0)),
                          "schedule": s, "psi": "log", "g": g, "phi_inv": spec}
                    cases.append((f"ta_mpo-{s}-phi_inv={fmt(spec)}-g={g}", name, {**hp, **ln}, hp, {"range": rg}))
    return cases


def inputs_for(case_id, spec):
    rng = case_rng("inputs-" + case_id)
    shift = spec.get("kto_shift")
    if shift == "positive":     # every D > 0, so the batch mean is positive and z0 > 0
        return draw_inputs(rng, (-15.0, -0.05), (-30.0, -15.0))
    if shift == "negative":     # every D < 0, so z0 = max(0, mean) = 0
        return draw_inputs(rng, (-30.0, -15.0), (-15.0, -0.05))
    if shift == "mixed":
        return draw_inputs(rng, FULL)
    return draw_inputs(rng, spec["range"])


def run_case(case, length_normalize, progress=None):
    cid, name, lib_hp, ref_hp, spec = case
    X = inputs_for(cid + f"-ln{int(length_normalize)}", spec)
    full = {**SPEC_DEFAULTS[name], **ref_hp}
    Xr = normalized(X) if length_normalize else X
    if progress is not None:
        Xr = dict(Xr)
        Xr["t"] = np.full(X["lw"].shape, float(progress))
    ref_fn = ref_ta_mpo_eq13 if spec.get("eq13") else REFS[name]
    ref = ref_fn(Xr, full)
    got = mpo.objective(name, **lib_hp)(make_batch(X, progress))
    label = f"{name} [{cid}]" + (" length_normalize=True" if length_normalize else "")
    shown = {**lib_hp}
    assert_matches(label, shown, Xr if not length_normalize else {**X, "normalized_lw": Xr["lw"],
                                                                 "normalized_ll": Xr["ll"],
                                                                 "normalized_rw": Xr["rw"],
                                                                 "normalized_rl": Xr["rl"]},
                   got, ref)


CASES = build_cases(False)
LN_CASES = build_cases(True)


# --------------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_formula(case):
    run_case(case, length_normalize=False)


@pytest.mark.parametrize("case", LN_CASES, ids=[c[0] for c in LN_CASES])
def test_formula_length_normalized(case):
    run_case(case, length_normalize=True)


TA_SCALAR_CASES = [c for c in CASES if c[1] == "ta_mpo"]


@pytest.mark.parametrize("progress", [0.0, 0.3, 0.75, 1.0])
@pytest.mark.parametrize("case", TA_SCALAR_CASES, ids=[c[0] for c in TA_SCALAR_CASES])
def test_ta_mpo_scalar_progress(case, progress):
    run_case(case, length_normalize=False, progress=progress)


PSI_CASES = []
for _m in MAP_NAMES:
    for _form in ("str", "dict"):
        _rng = case_rng(f"psi-{_m}-{_form}")
        if _form == "str":
            _spec, _rg = _m, map_range(_m)
        else:
            _spec, _rg = draw_map(_rng, _m)
        PSI_CASES.append((f"psi={fmt(_spec)}", _spec, _rg, float(_rng.uniform(0.01, 3.0))))


@pytest.mark.parametrize("objective_name", ["mpo_1s", "ta_mpo"])
@pytest.mark.parametrize("psi_case", PSI_CASES, ids=[c[0] for c in PSI_CASES])
def test_psi_as_written(objective_name, psi_case):
    """psi(pw) enters without a difference: "log" is log p, eps_negentropy log(p + eps) + 1, the
    others exactly as written in the specification (logit log(p/(1-p)), l2 p, tsallis q/(q-1) p^(q-1),
    sinh asinh(p/b), tanh artanh(2p - 1))."""
    cid, spec, rg, lam = psi_case
    if objective_name == "mpo_1s":
        hp = {"lam": lam, "psi": spec, "g": "logsigmoid", "phi_inv": "logit"}
    else:
        hp = {"beta": lam, "gamma": 0.5, "schedule": "linear", "psi": spec, "g": "logsigmoid", "phi_inv": "log"}
    case = (f"{objective_name}-{cid}", objective_name, hp, hp, {"range": rg})
    run_case(case, length_normalize=False)


def _cli_objectives():
    exe = Path(sys.executable).parent / "mpo"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "mpo.cli"]
    out = subprocess.run(cmd + ["objectives", "--json"], check=True, capture_output=True, text=True).stdout
    return {o["name"]: o for o in json.loads(out)["objectives"]}


@pytest.fixture(scope="module")
def cli_objectives():
    return _cli_objectives()


def test_every_objective_has_a_reference(cli_objectives):
    assert set(cli_objectives) == set(REFS), (sorted(cli_objectives), sorted(REFS))
    assert set(mpo.list_objectives()) == set(REFS)


def test_length_normalize_list_is_complete(cli_objectives):
    listed = {n for n, o in cli_objectives.items() if "length_normalize" in o["hyperparameters"]}
    assert listed == set(LENGTH_NORMALIZED), sorted(listed ^ set(LENGTH_NORMALIZED))


@pytest.mark.parametrize("name", list(REFS))
def test_documented_defaults(name, cli_objectives):
    """With no hyper-parameters the loss equals the reference at the defaults the CLI documents
    (which must also be the ones this file assumes)."""
    doc = dict(cli_objectives[name]["hyperparameters"])
    assert doc.pop("length_normalize", False) is False
    assert doc.pop("squash_density", False) is False
    assert doc.pop("sft_normalize", "same") == "same"
    assert doc == SPEC_DEFAULTS[name], (doc, SPEC_DEFAULTS[name])
    rng = case_rng("defaults-" + name)
    X = draw_inputs(rng, FULL)
    got = mpo.objective(name)(make_batch(X))
    assert_matches(f"{name} [defaults]", doc, X, got, REFS[name](X, doc))


def test_kto_batch_reference_point_couples_pairs():
    """z0 = max(0, mean of all 2B log-ratios): changing one pair's inputs changes every pair's loss."""
    rng = case_rng("kto-coupling")
    X = draw_inputs(rng, (-15.0, -0.05), (-30.0, -15.0))
    hp = {"beta": 0.7, "lambda_d": 1.3, "lambda_u": 0.8, "reference_point": "batch"}
    obj = mpo.objective("kto", **hp)
    got = obj(make_batch(X))
    assert_matches("kto [coupling]", hp, X, got, ref_kto(X, hp))
    Y = dict(X)
    Y["rw"] = X["rw"].copy()
    Y["rw"][0] -= 10.0
    got2 = obj(make_batch(Y))
    assert_matches("kto [coupling, perturbed]", hp, Y, got2, ref_kto(Y, hp))
    assert np.all(got2[1:] != got[1:])
