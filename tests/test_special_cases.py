"""The MPO family contains the named objectives exactly (MPO chapter, section 3 and Table 3)."""

import numpy as np
import pytest

import mpo
from conftest import random_batch

CASES = [
    # (title, general form, named form, scale[, progress]): general == scale * named, to 1e-12 in float64
    ("mpo_2s(logsigmoid, log) = dpo", ("mpo_2s", dict(beta=0.3, g="logsigmoid", phi_inv="log")), ("dpo", dict(beta=0.3)), 1.0),
    ("mpo_1s(log, logsigmoid, logit) = orpo", ("mpo_1s", dict(lam=0.7, psi="log", g="logsigmoid", phi_inv="logit")),
     ("orpo", dict(lam=0.7)), 1.0),
    ("mpo_1s(log, logsigmoid, log, lam=1) = cpo(beta=1, alpha=1)",
     ("mpo_1s", dict(lam=1.0, psi="log", g="logsigmoid", phi_inv="log")), ("cpo", dict(beta=1.0, alpha=1.0)), 1.0),
    ("mpo_1s(log, logsigmoid, log, lam) = lam cpo(beta=1, alpha=1/lam)",
     ("mpo_1s", dict(lam=2.0, psi="log", g="logsigmoid", phi_inv="log")), ("cpo", dict(beta=1.0, alpha=0.5)), 2.0),
    ("mpo_1s(log, identity, log, lam=1) = lpo(lam=2)",
     ("mpo_1s", dict(lam=1.0, psi="log", g="identity", phi_inv="log")), ("lpo", dict(lam=2.0)), 1.0),
    ("mpo_2s(phi_inv=tanh, beta) = mpo_2s(phi_inv=logit, beta/2)",
     ("mpo_2s", dict(beta=0.6, phi_inv="tanh")), ("mpo_2s", dict(beta=0.3, phi_inv="logit")), 1.0),
    ("mpo_2s(tsallis q=2, beta) = mpo_2s(l2, 2 beta)",
     ("mpo_2s", dict(beta=0.5, phi_inv={"name": "tsallis", "q": 2.0})), ("mpo_2s", dict(beta=1.0, phi_inv="l2")), 1.0),
    ("mpo_2s(tsallis q=1) = dpo", ("mpo_2s", dict(beta=0.4, phi_inv={"name": "tsallis", "q": 1.0})), ("dpo", dict(beta=0.4)), 1.0),
    ("mpo_2s(eps_negentropy eps=0) = dpo",
     ("mpo_2s", dict(beta=0.4, phi_inv={"name": "eps_negentropy", "eps": 0.0})), ("dpo", dict(beta=0.4)), 1.0),
    ("rdpo(alpha=0) = dpo", ("rdpo", dict(beta=0.25, alpha=0.0)), ("dpo", dict(beta=0.25)), 1.0),
    ("fdpo(reverse_kl) = dpo", ("fdpo", dict(beta=0.25, divergence="reverse_kl")), ("dpo", dict(beta=0.25)), 1.0),
    ("ta_mpo at t=1 with gamma=0 = cpo(alpha=0)",
     ("ta_mpo", dict(beta=0.3, gamma=0.0, schedule="linear")), ("cpo", dict(beta=0.3, alpha=0.0)), 1.0, 1.0),
    ("ta_mpo with length_normalize at t=1 = simpo",
     ("ta_mpo", dict(beta=2.0, gamma=0.5, schedule="linear", length_normalize=True)), ("simpo", dict(beta=2.0, gamma=0.5)), 1.0, 1.0),
    ("ta_mpo(psi=log, g=logsigmoid, phi_inv=log) = its default form",
     ("ta_mpo", dict(beta=0.3, gamma=0.1, psi="log", g="logsigmoid", phi_inv="log")), ("ta_mpo", dict(beta=0.3, gamma=0.1)), 1.0),
]


@pytest.mark.parametrize("title,general,named,scale,progress", [c if len(c) == 5 else (*c, 0.37) for c in CASES],
                         ids=[c[0] for c in CASES])
def test_special_case(title, general, named, scale, progress):
    batch = random_batch(seed=3, progress=progress)
    a = mpo.objective(general[0], **general[1])(batch)
    b = mpo.objective(named[0], **named[1])(batch)
    np.testing.assert_allclose(a, scale * b, rtol=1e-12, atol=1e-12)


def test_ta_mpo_at_start_is_sft():
    batch = random_batch(seed=4, progress=0.0)
    for schedule in ("linear", "quadratic"):
        np.testing.assert_allclose(mpo.objective("ta_mpo", schedule=schedule)(batch), mpo.objective("sft")(batch), rtol=1e-14)


def test_ta_mpo_schedules():
    t = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    batch = random_batch(size=5, progress=t)
    for schedule, expected in [("linear", t), ("quadratic", t**2), ("sigmoid", 1 / (1 + np.exp(-20 * (t - 0.75))))]:
        alpha = mpo.objective("ta_mpo", schedule=schedule).terms(batch)["alpha"]
        np.testing.assert_allclose(alpha, expected, rtol=1e-14)


def test_slic_with_large_margin_is_lpo_plus_delta():
    batch = random_batch(seed=5)
    delta = 1e3  # the hinge is always active
    np.testing.assert_allclose(
        mpo.objective("slic", lam=0.4, delta=delta)(batch), mpo.objective("lpo", lam=1.4)(batch) + delta, rtol=1e-12
    )


def test_rrhf_when_ranked_right_is_scaled_sft():
    batch = random_batch(seed=6)
    lw = batch.logp_chosen
    ll = lw * batch.len_rejected / batch.len_chosen - 1.0  # ll/|l| < lw/|w|: the ranking term is zero
    b = batch._replace(logp_chosen=lw, logp_rejected=ll)
    np.testing.assert_allclose(mpo.objective("rrhf", lam=0.6)(b), 0.6 * mpo.objective("sft")(b), rtol=1e-14)


def test_simpo_with_unit_lengths_is_cpo_without_sft():
    batch = random_batch(seed=7)._replace(len_chosen=np.ones(16), len_rejected=np.ones(16))
    np.testing.assert_allclose(
        mpo.objective("simpo", beta=0.3, gamma=0.0)(batch), mpo.objective("cpo", beta=0.3, alpha=0.0)(batch), rtol=1e-14
    )


def test_learned_objectives_start_at_named_ones():
    batch = random_batch(seed=8)
    pairs = [
        (mpo.learned_objective("dpo", beta=0.3), mpo.objective("dpo", beta=0.3)),
        (mpo.learned_objective("orpo", lam=0.6), mpo.objective("orpo", lam=0.6)),
        (mpo.learned_objective("orpo", learn=("psi", "phi_inv"), lam=0.6), mpo.objective("orpo", lam=0.6)),
        (mpo.learned_objective("cpo", beta=0.4, alpha=0.7), mpo.objective("cpo", beta=0.4, alpha=0.7)),
        (mpo.learned_objective("ta_mpo", beta=0.3, gamma=0.2), mpo.objective("ta_mpo", beta=0.3, gamma=0.2)),
        (mpo.learned_objective("dpo", beta=0.3, logp_norm=(-20.0, 7.0), margin_norm=(0.5, 3.0)), mpo.objective("dpo", beta=0.3)),
        (mpo.learned_objective("orpo", lam=0.6, logp_norm=(-20.0, 7.0), margin_norm=(0.0, 3.0), hidden_input="squashed"),
         mpo.objective("orpo", lam=0.6)),
        (mpo.learned_objective("dpo", beta=0.3, logp_norm=(-20.0, 7.0), hidden_input="squashed"), mpo.objective("dpo", beta=0.3)),
    ]
    for learned, named in pairs:
        np.testing.assert_allclose(learned(batch), named(batch), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name,hp", [("sft", {}), ("cpo", {"beta": 0.3, "alpha": 0.7}), ("orpo", {"lam": 0.4}),
                                     ("mpo_1s", {"lam": 0.4}), ("ta_mpo", {"beta": 0.3})])
def test_sft_normalize(name, hp):
    batch = random_batch(seed=9)
    lw, nw = batch.logp_chosen, batch.len_chosen
    base = mpo.objective(name, **hp).terms(batch)

    def sft(**kw):
        return mpo.objective(name, **hp, **kw).terms(batch)

    np.testing.assert_allclose(sft(sft_normalize="sum")["sft"], base["sft"], rtol=1e-14)
    np.testing.assert_allclose(sft(sft_normalize="mean")["sft"], -lw / nw, rtol=1e-14)
    # batch_tokens: its batch mean is the token-mean NLL over all chosen tokens of the batch
    np.testing.assert_allclose(np.mean(sft(sft_normalize="batch_tokens")["sft"]), -lw.sum() / nw.sum(), rtol=1e-14)
    # with length_normalize the rest of the formula is per token, while "sum" keeps the SFT term summed
    both = sft(length_normalize=True, sft_normalize="sum")
    np.testing.assert_allclose(both["sft"], -lw, rtol=1e-14)
    if "po" in base:
        np.testing.assert_allclose(both["po"], sft(length_normalize=True)["po"], rtol=1e-14)
    # the preference term does not change with sft_normalize
    if "po" in base:
        np.testing.assert_allclose(sft(sft_normalize="mean")["po"], base["po"], rtol=1e-14)


def test_two_step_objectives():
    two = {n for n in mpo.list_objectives() if mpo.objective(n).two_step}
    assert two == {"dpo", "ipo", "rdpo", "simpo", "kto", "fdpo", "mpo_2s"}
    assert all(mpo.objective(n).two_step for n in mpo.list_objectives() if mpo.objective(n).needs_reference)
