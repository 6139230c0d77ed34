"""The objective contract: gradient signs, errors, files, learned parameters, flags."""

import json

import numpy as np
import pytest

import mpo
from conftest import SAMPLE_HP, random_batch, to_torch

torch = pytest.importorskip("torch")


def _grads(obj, batch):
    tb = to_torch(batch)
    loss = obj(tb)
    gw, gl = torch.autograd.grad(loss.sum(), [tb.logp_chosen, tb.logp_rejected], allow_unused=True)
    zero = torch.zeros_like(tb.logp_chosen)
    return (gw if gw is not None else zero).numpy(), (gl if gl is not None else zero).numpy()


def _monotone_objectives():
    objs = {n: mpo.objective(n, **SAMPLE_HP[n]) for n in mpo.list_objectives() if n != "ipo"}
    for init in ("dpo", "orpo", "cpo", "ta_mpo"):
        base = mpo.learned_objective(init)
        theta = mpo.flat_params(base)
        objs[f"learned_{init}"] = mpo.with_flat_params(base, theta + 0.5 * np.random.default_rng(0).normal(size=theta.shape))
    return objs


@pytest.mark.parametrize("scale", [1.0, 100.0], ids=["token-scale", "trajectory-scale"])
@pytest.mark.parametrize("name,obj", list(_monotone_objectives().items()))
def test_raising_chosen_never_raises_loss_and_raising_rejected_never_lowers_it(name, obj, scale):
    batch = random_batch(seed=21, size=64, low=-40.0 * scale, high=-0.05)
    gw, gl = _grads(obj, batch)
    assert np.all(gw <= 1e-12), f"{name}: d loss / d lw > 0 at {np.argmax(gw)}"
    assert np.all(gl >= -1e-12), f"{name}: d loss / d ll < 0 at {np.argmin(gl)}"


def test_ipo_is_the_known_exception():
    """IPO regresses the margin to 1/(2 tau): beyond the target, raising lw raises the loss."""
    b = mpo.PairBatch(np.array([-1.0]), np.array([-30.0]), np.array([-10.0]), np.array([-10.0]))
    gw, _ = _grads(mpo.objective("ipo", tau=0.1), b)
    assert gw[0] > 0


def test_needs_flags():
    ref = {n for n in mpo.list_objectives() if mpo.objective(n).needs_reference}
    assert ref == {"dpo", "ipo", "rdpo", "kto", "fdpo", "mpo_2s"}
    assert {n for n in mpo.list_objectives() if mpo.objective(n).needs_lengths} == {"rdpo", "simpo", "rrhf"}
    assert mpo.objective("orpo", length_normalize=True).needs_lengths
    assert [n for n in mpo.list_objectives() if mpo.objective(n).needs_progress] == ["ta_mpo"]


@pytest.mark.parametrize("name", mpo.list_objectives())
def test_chosen_only_means_no_gradient_reaches_the_rejected(name):
    """``chosen_only`` lets a trainer skip the rejected trajectories' backward pass (the bench does), so
    it must hold exactly: no gradient to the rejected log-likelihood, for every option of the objective."""
    batch = random_batch(seed=5, size=64, low=-400.0, high=-0.05)
    variants = [{}, {"length_normalize": True}] if "length_normalize" in mpo.objective(name).spec.params else [{}]
    for extra in variants:
        obj = mpo.objective(name, **{**SAMPLE_HP[name], **extra})
        _, gl = _grads(obj, batch)
        if obj.chosen_only:
            assert np.all(gl == 0.0), (name, extra)
        else:
            assert np.any(gl != 0.0), (name, extra)


def test_list_objectives_has_every_name():
    want = {"sft", "dpo", "ipo", "cpo", "orpo", "rdpo", "simpo", "rrhf", "slic", "lpo", "kto", "fdpo", "mpo_2s",
            "mpo_1s", "ta_mpo"}
    assert set(mpo.list_objectives()) == want


@pytest.mark.parametrize("call,message", [
    (lambda: mpo.objective("dpoo"), "unknown objective 'dpoo'.*Did you mean 'dpo'"),
    (lambda: mpo.objective("dpo", bta=0.1), "no hyper-parameter 'bta'.*Did you mean 'beta'"),
    (lambda: mpo.objective("dpo", beta=-1.0), "'beta': must be > 0"),
    (lambda: mpo.objective("dpo", beta="big"), "'beta': expected a finite number"),
    (lambda: mpo.objective("dpo", beta=float("nan")), "expected a finite number"),
    (lambda: mpo.objective("orpo", lam=-0.1), "must be >= 0"),
    (lambda: mpo.objective("ta_mpo", schedule="cubic"), "expected one of linear, quadratic, sigmoid"),
    (lambda: mpo.objective("orpo", length_normalize=1), "expected true or false"),
    (lambda: mpo.objective("mpo_2s", phi_inv="logitt"), "unknown mirror map 'logitt'.*Did you mean 'logit'"),
    (lambda: mpo.objective("mpo_2s", phi_inv={"name": "tsallis", "qq": 2}), "no parameter 'qq'; it takes q.*Did you mean 'q'"),
    (lambda: mpo.objective("mpo_2s", phi_inv={"name": "tsallis", "q": -1}), "q must be > 0"),
    (lambda: mpo.objective("mpo_2s", g="log"), "unknown link g 'log'"),
    (lambda: mpo.objective("mpo_1s", g=mpo.learned_objective("dpo").params["phi_inv"]), "role 'logp' cannot be used"),
    (lambda: mpo.objective_from_dict({"nam": "dpo"}), "needs a 'name'"),
    (lambda: mpo.learned_objective("simpo"), "learned objectives start at"),
    (lambda: mpo.learned_objective("dpo", learn=("psi",)), "learnable parts are g, phi_inv"),
    (lambda: mpo.learned_objective("dpo", learn=()), "learn names no part"),
    (lambda: mpo.learned_objective("dpo", learn=("g", "g")), "learn names a part twice"),
    # a mirror map's parameter given as text or a truth value (float("2") would have taken the text)
    (lambda: mpo.objective("mpo_2s", phi_inv={"name": "tsallis", "q": "2"}), "parameter 'q' must be a finite number, got '2'"),
    (lambda: mpo.objective("mpo_2s", phi_inv={"name": "tsallis", "q": True}), "parameter 'q' must be a finite number"),
])
def test_clear_errors_for_bad_names_and_values(call, message):
    with pytest.raises(mpo.ConfigError, match=message):
        call()


def test_missing_inputs_are_named():
    lw, ll = np.array([-1.0, -2.0]), np.array([-2.0, -1.0])
    with pytest.raises(mpo.InputError, match="needs reference log-likelihoods"):
        mpo.objective("dpo")(mpo.PairBatch(lw, ll))
    with pytest.raises(mpo.InputError, match=r"needs lengths \(its formula\)"):
        mpo.objective("simpo")(mpo.PairBatch(lw, ll))
    with pytest.raises(mpo.InputError, match=r"needs lengths \(length_normalize=True\)"):
        mpo.objective("cpo", length_normalize=True)(mpo.PairBatch(lw, ll))
    with pytest.raises(mpo.InputError, match="pass progress"):
        mpo.objective("ta_mpo")(mpo.PairBatch(lw, ll))
    with pytest.raises(mpo.InputError, match="shape"):
        mpo.objective("cpo")(mpo.PairBatch(lw, ll[:1]))
    with pytest.raises(mpo.InputError, match="takes an mpo.PairBatch"):
        mpo.objective("cpo")((lw, ll))
    # a reference-free objective ignores references it does not need
    assert mpo.objective("cpo")(mpo.PairBatch(lw, ll)).shape == (2,)


def _all_for_files():
    objs = {n: mpo.objective(n, **SAMPLE_HP[n]) for n in mpo.list_objectives()}
    objs["learned_orpo"] = mpo.learned_objective("orpo", lam=0.3, logp_norm=(-12.0, 4.0))
    objs["learned_orpo_squashed"] = mpo.learned_objective("orpo", lam=0.3, logp_norm=(-12.0, 4.0), hidden_input="squashed")
    objs["mpo_2s_eps"] = mpo.objective("mpo_2s", phi_inv={"name": "eps_negentropy", "eps": 0.05}, squash_density=True)
    return objs


@pytest.mark.parametrize("name,obj", list(_all_for_files().items()))
def test_save_load_round_trip(tmp_path, name, obj):
    path = mpo.save_objective(obj, tmp_path / f"{name}.json", metadata={"found_on": "test"})
    loaded = mpo.load_objective(path)
    assert loaded.to_dict() == obj.to_dict()
    assert mpo.objective_from_dict(json.loads(json.dumps(obj.to_dict()))).to_dict() == obj.to_dict()
    batch = random_batch(seed=31)
    np.testing.assert_array_equal(loaded(batch), obj(batch))
    assert mpo.read_objective_file(path)["metadata"] == {"found_on": "test"}
    assert not list(tmp_path.glob(".*.tmp"))  # nothing half-written left behind


def test_bad_objective_files(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(mpo.FileFormatError, match="not valid JSON"):
        mpo.load_objective(p)
    p.write_text(json.dumps({"format": "something"}))
    with pytest.raises(mpo.FileFormatError, match="not an objective file"):
        mpo.load_objective(p)
    p.write_text(json.dumps({"format": "mpo-objective", "version": 1, "objective": {"name": "dpo", "params": {"bta": 1}}}))
    with pytest.raises(mpo.FileFormatError, match=r"x.json: .*no hyper-parameter 'bta'"):
        mpo.load_objective(p)
    with pytest.raises(mpo.FileFormatError, match="no such objective file"):
        mpo.load_objective(tmp_path / "missing.json")


def test_learned_parameters_flat_and_named():
    obj = mpo.learned_objective("orpo")
    theta = mpo.flat_params(obj)
    assert theta.shape == (3 * (3 * 126 + 1) + 1 + 2 + 2,)  # g has 1 skip, psi and phi_inv 2 each
    named = mpo.named_params(obj)
    assert set(named) == {"g", "psi", "phi_inv"} and named["g"]["w_in"].shape == (126,)
    again = mpo.with_flat_params(obj, theta)
    np.testing.assert_array_equal(mpo.flat_params(again), theta)
    with pytest.raises(mpo.ConfigError, match="flat parameters have length"):
        mpo.with_flat_params(obj, theta[:-1])
    # the hidden layer is split equally among the nine activations
    from mpo.learned import ACTIVATIONS

    assert len(ACTIVATIONS) == 9 and 126 % 9 == 0


def test_learned_functions_are_monotone_for_any_parameters():
    rng = np.random.default_rng(5)
    x = np.linspace(-60.0, 5.0, 4001)
    for role, hidden_input in [(r, h) for r in ("g", "logp") for h in ("affine", "squashed")]:
        f = mpo.learned.init_function(role, "logsigmoid" if role == "g" else "logit", seed=1, shift=-10.0, scale=5.0,
                                      hidden_input=hidden_input)
        for _ in range(5):
            g = f.with_flat(rng.normal(size=f.size) * 2.0)
            y = g(np, x)
            assert np.all(np.isfinite(y))
            assert np.all(np.diff(y) >= -1e-9 * np.maximum(1.0, np.abs(y[1:]))), role


def test_squashed_hidden_units_keep_their_slope_at_any_input_scale():
    """With hidden_input "squashed" the hidden sum is in the input's units: the same parameters on inputs
    s times larger give s times the function (skips and bias zeroed), so a perturbation moves the
    objective as much at trajectory scale (thousands of nats) as at scale 1. With "affine" the hidden
    part stays the same size while the inputs grow, so its slope falls as 1/s: at s = 1e4 a search of the
    hidden weights cannot move the objective (docs/discovery.md)."""
    rng = np.random.default_rng(3)
    u = np.linspace(-4.0, 3.0, 701)
    theta = rng.normal(size=mpo.learned.init_function("logp", "log", hidden=18).size)
    theta[-3:] = 0.0  # bias and both skips
    hidden = {}
    for kind in ("affine", "squashed"):
        for s in (1.0, 100.0, 1e4):
            f = mpo.learned.init_function("logp", "log", hidden=18, shift=0.0, scale=s, hidden_input=kind).with_flat(theta)
            hidden[kind, s] = f(np, s * u)
    for s in (100.0, 1e4):
        np.testing.assert_allclose(hidden["squashed", s], s * hidden["squashed", 1.0], rtol=1e-9, atol=1e-9 * s)
        np.testing.assert_allclose(hidden["affine", s], hidden["affine", 1.0], rtol=1e-9, atol=1e-9)
    assert np.ptp(hidden["squashed", 1.0]) > 0.1  # the hidden part is not trivially zero


def test_learned_function_files_before_hidden_input_read_as_affine(tmp_path):
    obj = mpo.learned_objective("orpo", lam=0.2, hidden=9, logp_norm=(-5.0, 2.0))
    doc = json.loads(json.dumps(obj.to_dict()))
    for part in ("g", "psi", "phi_inv"):
        assert doc["params"][part]["learned"].pop("hidden_input") == "affine"
    assert mpo.objective_from_dict(doc).to_dict() == obj.to_dict()
    doc["params"]["g"]["learned"]["hidden_input"] = "squash"
    with pytest.raises(mpo.ConfigError, match="hidden_input must be one of affine, squashed.*Did you mean 'squashed'"):
        mpo.objective_from_dict(doc)
    with pytest.raises(mpo.ConfigError, match="cannot start at the identity"):
        mpo.learned.init_function("g", "identity", hidden=9, hidden_input="squashed")


def test_objective_describe_and_replace():
    obj = mpo.objective("dpo", beta=0.2)
    assert "beta=0.2" in obj.describe()
    assert obj.replace(beta=0.5).params["beta"] == 0.5 and obj.params["beta"] == 0.2


def test_objective_files_with_non_finite_numbers_are_refused(tmp_path):
    from mpo.errors import FileFormatError

    obj = mpo.learned_objective("orpo", lam=0.1)
    path = mpo.save_objective(obj, tmp_path / "found.json")
    doc = json.loads(path.read_text())
    doc["objective"]["params"]["lam"] = float("nan")
    path.write_text(json.dumps(doc))  # Python writes NaN, and would read it back
    with pytest.raises(FileFormatError, match=r"objective.params.lam: NaN or infinity"):
        mpo.load_objective(path)
    flat = mpo.save_objective(obj, tmp_path / "w.json")
    text = flat.read_text()
    doc = json.loads(text)

    def poison(node):  # the first learned weight anywhere becomes Infinity
        if isinstance(node, dict):
            for k, v in node.items():
                if isinstance(v, list) and v and isinstance(v[0], (int, float)):
                    v[0] = float("inf")
                    return True
                if poison(v):
                    return True
        return False

    assert poison(doc["objective"])
    flat.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match="NaN or infinity"):
        mpo.load_objective(flat)
    with pytest.raises(FileFormatError, match="is a folder"):
        mpo.load_objective(tmp_path)
    (tmp_path / "latin1.json").write_bytes('{"format": "mpo-objective", "x": "caf\xe9"}'.encode("latin-1"))
    with pytest.raises(FileFormatError, match="not UTF-8"):
        mpo.load_objective(tmp_path / "latin1.json")


@pytest.mark.parametrize("params", [[0.1], "beta=0.1", None, 3])
def test_params_that_are_not_a_mapping_are_refused(params, tmp_path):
    """Through the Python API and in an objective file: the fix, never a TypeError from dict()."""
    import json

    from mpo.errors import ConfigError, FileFormatError
    from mpo.objectives import Objective

    with pytest.raises(ConfigError, match=r"objective 'dpo': params must be a mapping .*e\.g\."):
        Objective("dpo", params)
    if params is None:  # a file's "params": null means no parameters
        assert mpo.objective_from_dict({"name": "dpo", "params": None}).params["beta"] == 0.1
        return
    f = tmp_path / "o.json"
    f.write_text(json.dumps({"format": "mpo-objective", "version": 1, "objective": {"name": "dpo", "params": params}}))
    with pytest.raises(FileFormatError, match=rf"{f.name}: objective 'dpo': params must be a mapping"):
        mpo.load_objective(f)


def test_objective_facts_live_on_the_objective():
    """Display names, length-averaging and beta are read from the objective (trainer, tables), not by name."""
    assert mpo.objective("simpo").display_name == "SimPO" and mpo.objective("ta_mpo").display_name == "TA-MPO"
    assert mpo.objective("simpo").length_normalizes and not mpo.objective("dpo").length_normalizes
    assert mpo.objective("dpo", length_normalize=True).length_normalizes
    assert mpo.objective("dpo", beta=0.3).beta == 0.3 and mpo.objective("sft").beta is None
    from eval.report import display_objective

    assert display_objective("simpo") == "SimPO" and display_objective("ta_mpo", "quadratic").startswith("TA-MPO")
