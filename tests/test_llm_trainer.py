"""MPOTrainer against TRL: the same model and batch give the same loss and gradients.

* dpo            == DPOTrainer(loss_type="sigmoid"), with LoRA (reference = adapters disabled) and with an
                    explicit reference model; metrics equal too
* ipo (length_normalize) == DPOTrainer(loss_type="ipo"); dpo (length_normalize) == "sigmoid_norm";
  fdpo (js)      == DPOTrainer(f_divergence_type="js_divergence")
* simpo          == trl.experimental CPOTrainer(loss_type="simpo", cpo_alpha=0)
* cpo            == CPOTrainer(loss_type="sigmoid"): the preference term exactly (cpo_alpha=0); the whole
                    loss on batches whose chosen completions have one length n, with alpha = cpo_alpha / n
                    (TRL's SFT term is a token mean over the batch, mpo's a per-pair sum)
* orpo (length_normalize) == ORPOTrainer: the odds-ratio term and its gradient exactly on any batch; the
                    whole loss on batches with a one-token prompt and equal chosen lengths (TRL's NLL is a
                    token mean over prompt and completion)

plus: a reference-free objective runs no reference forward pass and loads no reference model; TA-MPO
gets progress = global_step / max_steps and logs alpha, sft and po; conversational data goes through the
chat template; gradient checkpointing leaves loss and gradients unchanged; on CPU the fused head scores
only the completion positions (``compact_scoring``) and gives what TRL's every-position scoring gives;
a chosen-only objective (SFT) runs the chosen rows alone, with the whole batch's loss and gradients.
"""

from __future__ import annotations

import contextlib
import copy
import json
from unittest import mock

import pytest

import llm_helpers  # noqa: F401  (sets the offline environment)
from llm_helpers import one_torch_thread  # noqa: F401  (autouse fixture)
import tiny_lm

torch = pytest.importorskip("torch")
trl = pytest.importorskip("trl")
from datasets import Dataset  # noqa: E402
from peft import LoraConfig  # noqa: E402
from trl import DPOConfig, DPOTrainer  # noqa: E402

import mpo  # noqa: E402
from llm.trainer import MPOTrainer, compact_scoring  # noqa: E402
from mpo.errors import ConfigError  # noqa: E402

TOL = 1e-6


@pytest.fixture(scope="module")
def tok():
    return tiny_lm.tiny_tokenizer()


@pytest.fixture(scope="module")
def base(tok):
    return tiny_lm.tiny_llama(tok, seed=0)


@pytest.fixture(scope="module")
def rows():
    return Dataset.from_list(tiny_lm.preference_rows(16, seed=1))


def cfg(cls=DPOConfig, **kw):
    base_kw = dict(output_dir="/tmp/mpo-test-unused", per_device_train_batch_size=8, max_steps=4, bf16=False,
                   report_to="none", save_strategy="no", use_cpu=True, logging_steps=1, disable_dropout=True)
    if cls is DPOConfig:
        base_kw["activation_checkpointing"] = False
    return cls(**{**base_kw, **kw})


def lora():
    return LoraConfig(r=8, lora_alpha=16, target_modules="all-linear", lora_dropout=0.0)


def perturb_lora(*models, seed=1):
    """Give every LoRA B matrix the same random values in each model (so policy != reference)."""
    g = torch.Generator().manual_seed(seed)
    params = [dict(m.named_parameters()) for m in models]
    with torch.no_grad():
        for name in params[0]:
            if "lora_B" in name:
                v = torch.randn(params[0][name].shape, generator=g) * 0.05
                for p in params:
                    p[name].copy_(v)


def perturbed_copy(model, seed=2, scale=0.02):
    ref = copy.deepcopy(model)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in ref.parameters():
            p.add_(torch.randn(p.shape, generator=g) * scale)
    return ref


def loss_and_grads(trainer, inputs, loss_fn=None):
    model = trainer.model
    model.train()
    model.zero_grad(set_to_none=True)
    loss = loss_fn(model, inputs) if loss_fn else trainer.compute_loss(model, inputs)
    loss.backward()
    grads = {n: p.grad.detach().clone() for n, p in model.named_parameters() if p.grad is not None}
    return loss.detach(), grads


def assert_same(l1, g1, l2, g2, tol=TOL):
    """Loss and every gradient equal to ``tol``, relative to the magnitude where it exceeds 1."""
    loss_diff = abs(l1.item() - l2.item())
    assert loss_diff <= tol * max(1.0, abs(l1.item())), (l1.item(), l2.item())
    assert set(g1) == set(g2) and g1
    scale = max(g.abs().max().item() for g in g1.values())
    assert scale > 1e-4  # the gradients are not trivially zero
    worst = max((g1[n] - g2[n]).abs().max().item() for n in g1)
    print(f"[parity] loss {l1.item():.6f} diff {loss_diff:.1e}; max |grad| {scale:.2e} diff {worst:.1e}")
    assert worst <= tol * max(1.0, scale), worst
    return worst


def first_batch(trainer):
    return next(iter(trainer.get_train_dataloader()))


# ------------------------------------------------------------------------------------------------
# DPOTrainer parity
# ------------------------------------------------------------------------------------------------


def test_dpo_matches_trl_with_lora(base, tok, rows):
    a = DPOTrainer(copy.deepcopy(base), args=cfg(beta=0.3), train_dataset=rows, processing_class=tok, peft_config=lora())
    b = MPOTrainer(copy.deepcopy(base), args=cfg(beta=0.3), train_dataset=rows, processing_class=tok, peft_config=lora(),
                   objective=mpo.objective("dpo", beta=0.3))
    perturb_lora(a.model, b.model)
    batch = first_batch(a)
    assert all(torch.equal(batch[k], v) for k, v in first_batch(b).items())  # same data pipeline
    la, ga = loss_and_grads(a, batch)
    lb, gb = loss_and_grads(b, batch)
    assert la.item() > 0.01
    assert_same(la, ga, lb, gb)
    assert b.reference_forward_passes == 1
    ma, mb = a._metrics["train"], b._metrics["train"]
    for key in ("rewards/chosen", "rewards/rejected", "rewards/accuracies", "rewards/margins", "logps/chosen",
                "logps/rejected", "logits/chosen", "logits/rejected", "entropy", "mean_token_accuracy", "num_tokens"):
        assert mb[key] == pytest.approx(ma[key], abs=1e-6), key
    assert "objective/margin" in mb


def _lora_output_dtype(model):
    """The dtype a LoRA layer of ``model`` returns under bf16 autocast."""
    from peft.tuners.lora import LoraLayer

    layer = next(m for m in model.modules() if isinstance(m, LoraLayer) and hasattr(m.get_base_layer(), "in_features"))
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        return layer(torch.randn(2, layer.get_base_layer().in_features)).dtype


def test_lora_sum_fp32_hooks_the_model_trl_wraps_and_one_given_wrapped(base, tok, rows):
    """lora_sum_fp32: the LoRA layers TRL makes (hooked as they are made, before any precompute) and those of
    a PEFT model passed in return fp32 under bf16 autocast; without it, bf16 (PEFT's own behaviour). The
    fp32 loss is unchanged: the hooks act only under autocast. remove_lora_sum_hooks undoes them."""
    from peft import get_peft_model

    plain = MPOTrainer(copy.deepcopy(base), args=cfg(), train_dataset=rows, processing_class=tok, peft_config=lora(),
                       objective=mpo.objective("dpo"))
    hooked = MPOTrainer(copy.deepcopy(base), args=cfg(), train_dataset=rows, processing_class=tok, peft_config=lora(),
                        objective=mpo.objective("dpo"), lora_sum_fp32=True)
    given = MPOTrainer(get_peft_model(copy.deepcopy(base), lora()), args=cfg(), train_dataset=rows, processing_class=tok,
                       objective=mpo.objective("dpo"), lora_sum_fp32=True)
    assert _lora_output_dtype(plain.model) == torch.bfloat16
    assert _lora_output_dtype(hooked.model) == _lora_output_dtype(given.model) == torch.float32
    perturb_lora(plain.model, hooked.model)
    batch = first_batch(plain)
    assert_same(*loss_and_grads(plain, batch), *loss_and_grads(hooked, batch), tol=0.0)
    given.remove_lora_sum_hooks()  # a stage done: the model goes on to the next stage unhooked
    assert _lora_output_dtype(given.model) == torch.bfloat16 and not given.lora_sum_hooks


def test_dpo_matches_trl_with_reference_model(base, tok, rows):
    ref = perturbed_copy(base)
    a = DPOTrainer(copy.deepcopy(base), ref_model=copy.deepcopy(ref), args=cfg(beta=0.2), train_dataset=rows,
                   processing_class=tok)
    b = MPOTrainer(copy.deepcopy(base), ref_model=copy.deepcopy(ref), args=cfg(beta=0.2), train_dataset=rows,
                   processing_class=tok, objective=mpo.objective("dpo", beta=0.2))
    batch = first_batch(a)
    assert_same(*loss_and_grads(a, batch), *loss_and_grads(b, batch))


@pytest.mark.parametrize("trl_kw,objective", [
    ({"loss_type": ["ipo"], "beta": 0.4}, mpo.objective("ipo", tau=0.4, length_normalize=True)),
    ({"loss_type": ["sigmoid_norm"], "beta": 0.5}, mpo.objective("dpo", beta=0.5, length_normalize=True)),
    ({"f_divergence_type": "js_divergence", "beta": 0.3}, mpo.objective("fdpo", beta=0.3, divergence="js")),
], ids=["ipo", "sigmoid_norm", "fdpo_js"])
def test_other_dpo_loss_types_match_trl(base, tok, rows, trl_kw, objective):
    ref = perturbed_copy(base, seed=3)
    a = DPOTrainer(copy.deepcopy(base), ref_model=copy.deepcopy(ref), args=cfg(**trl_kw), train_dataset=rows,
                   processing_class=tok)
    b = MPOTrainer(copy.deepcopy(base), ref_model=copy.deepcopy(ref), args=cfg(beta=trl_kw["beta"]), train_dataset=rows,
                   processing_class=tok, objective=objective)
    batch = first_batch(a)
    assert_same(*loss_and_grads(a, batch), *loss_and_grads(b, batch))


# ------------------------------------------------------------------------------------------------
# CPO / SimPO / ORPO (trl.experimental) parity
# ------------------------------------------------------------------------------------------------


def to_pair_format(inputs):
    """The DPOTrainer batch (chosen and rejected stacked) in the chosen_/rejected_ layout of CPO/ORPO."""
    ids, att, comp = inputs["input_ids"], inputs["attention_mask"], inputs["completion_mask"]
    b = ids.shape[0] // 2
    labels = ids.masked_fill(comp == 0, -100)
    return {"chosen_input_ids": ids[:b], "chosen_attention_mask": att[:b], "chosen_labels": labels[:b],
            "rejected_input_ids": ids[b:], "rejected_attention_mask": att[b:], "rejected_labels": labels[b:]}


def equal_length_batch(vocab: int, n_chosen=6, rejected=(3, 5, 6, 7), prompt_len: int = 1, seed: int = 0):
    """Chosen completions all of length n_chosen (or of the lengths in a tuple), a prompt of prompt_len
    tokens, right padding."""
    g = torch.Generator().manual_seed(seed)
    rows = []
    chosen = n_chosen if isinstance(n_chosen, tuple) else (n_chosen,) * len(rejected)
    for nc, nr in zip(chosen, rejected):
        prompt = torch.randint(7, vocab, (prompt_len,), generator=g).tolist()
        rows.append((prompt, torch.randint(7, vocab, (nc,), generator=g).tolist(),
                     torch.randint(7, vocab, (nr,), generator=g).tolist()))
    seqs = [p + c for p, c, _ in rows] + [p + r for p, _, r in rows]
    masks = [[0] * len(p) + [1] * len(c) for p, c, _ in rows] + [[0] * len(p) + [1] * len(r) for p, _, r in rows]
    width = max(map(len, seqs))
    pad = lambda x, v: x + [v] * (width - len(x))  # noqa: E731
    return {"input_ids": torch.tensor([pad(s, 0) for s in seqs]),
            "attention_mask": torch.tensor([pad([1] * len(s), 0) for s in seqs]),
            "completion_mask": torch.tensor([pad(m, 0) for m in masks])}


def experimental(name):
    mod = pytest.importorskip(f"trl.experimental.{name}")
    return mod


@pytest.fixture(scope="module")
def plain_rows():
    return Dataset.from_list(tiny_lm.preference_rows(8, seed=2))


def make_pair(base, tok, plain_rows, trl_trainer_cls, trl_cfg, objective):
    a = trl_trainer_cls(copy.deepcopy(base), args=trl_cfg, train_dataset=plain_rows, processing_class=tok)
    b = MPOTrainer(copy.deepcopy(base), args=cfg(), train_dataset=plain_rows, processing_class=tok, objective=objective)
    return a, b


def trl_loss(a):
    return lambda model, inputs: a.get_batch_loss_metrics(model, to_pair_format(inputs))[0]


def test_simpo_matches_trl_cpo_trainer(base, tok, plain_rows):
    cpo = experimental("cpo")
    a, b = make_pair(base, tok, plain_rows, cpo.CPOTrainer,
                     cfg(cpo.CPOConfig, loss_type="simpo", cpo_alpha=0.0, beta=2.5, simpo_gamma=0.7),
                     mpo.objective("simpo", beta=2.5, gamma=0.7))
    batch = first_batch(b)
    assert_same(*loss_and_grads(a, batch, trl_loss(a)), *loss_and_grads(b, batch))
    assert b.ref_model is None and b.reference_forward_passes == 0


def test_cpo_preference_term_matches_trl(base, tok, plain_rows):
    cpo = experimental("cpo")
    a, b = make_pair(base, tok, plain_rows, cpo.CPOTrainer, cfg(cpo.CPOConfig, loss_type="sigmoid", cpo_alpha=0.0, beta=0.3),
                     mpo.objective("cpo", beta=0.3, alpha=0.0))
    batch = first_batch(b)
    assert_same(*loss_and_grads(a, batch, trl_loss(a)), *loss_and_grads(b, batch))


def test_cpo_whole_loss_matches_trl_on_equal_chosen_lengths(base, tok, plain_rows):
    cpo = experimental("cpo")
    n = 6
    a, b = make_pair(base, tok, plain_rows, cpo.CPOTrainer, cfg(cpo.CPOConfig, loss_type="sigmoid", cpo_alpha=1.0, beta=0.3),
                     mpo.objective("cpo", beta=0.3, alpha=1.0 / n))
    batch = equal_length_batch(len(tok), n_chosen=n, prompt_len=3)
    assert_same(*loss_and_grads(a, batch, trl_loss(a)), *loss_and_grads(b, batch))
    # and with mpo's own alpha = 1 the SFT term is n times TRL's: the documented difference
    b.objective = mpo.objective("cpo", beta=0.3, alpha=1.0)
    lb, _ = loss_and_grads(b, batch)
    la, _ = loss_and_grads(a, batch, trl_loss(a))
    assert lb.item() > la.item() + 1.0


def test_cpo_whole_loss_matches_trl_on_any_batch_with_batch_token_sft(base, tok, plain_rows):
    """sft_normalize="batch_tokens" makes the SFT term TRL's token-mean NLL over the batch."""
    cpo = experimental("cpo")
    a, b = make_pair(base, tok, plain_rows, cpo.CPOTrainer, cfg(cpo.CPOConfig, loss_type="sigmoid", cpo_alpha=0.8, beta=0.3),
                     mpo.objective("cpo", beta=0.3, alpha=0.8, sft_normalize="batch_tokens"))
    batch = equal_length_batch(len(tok), n_chosen=(2, 5, 7, 4), rejected=(3, 6, 2, 5), prompt_len=3, seed=5)
    assert len(set(batch["completion_mask"][:4].sum(1).tolist())) == 4  # chosen completions of different lengths
    assert_same(*loss_and_grads(a, batch, trl_loss(a)), *loss_and_grads(b, batch))


def test_orpo_odds_ratio_term_matches_trl_on_any_batch(base, tok, plain_rows):
    orpo = experimental("orpo")
    # grad(lam = 1) - grad(lam = 0) isolates the odds-ratio term on both sides (the SFT terms differ).
    a1, b1 = make_pair(base, tok, plain_rows, orpo.ORPOTrainer, cfg(orpo.ORPOConfig, beta=1.0),
                       mpo.objective("orpo", lam=1.0, length_normalize=True))
    a0, b0 = make_pair(base, tok, plain_rows, orpo.ORPOTrainer, cfg(orpo.ORPOConfig, beta=0.0),
                       mpo.objective("orpo", lam=0.0, length_normalize=True))
    batch = first_batch(b1)
    (la1, ga1), (la0, ga0) = loss_and_grads(a1, batch, trl_loss(a1)), loss_and_grads(a0, batch, trl_loss(a0))
    (lb1, gb1), (lb0, gb0) = loss_and_grads(b1, batch), loss_and_grads(b0, batch)
    term_a, term_b = la1 - la0, lb1 - lb0
    assert term_a.item() > 0.1
    assert_same(term_a, {k: ga1[k] - ga0[k] for k in ga1}, term_b, {k: gb1[k] - gb0[k] for k in gb1})
    # TRL's log_odds_ratio metric is the mean of log sigmoid(log odds ratio)
    metrics = a1.get_batch_loss_metrics(a1.model, to_pair_format(batch))[1]
    assert -metrics["log_odds_ratio"] == pytest.approx(term_b.item(), abs=TOL)


def test_orpo_whole_loss_matches_trl_with_one_token_prompts(base, tok, plain_rows):
    orpo = experimental("orpo")
    a, b = make_pair(base, tok, plain_rows, orpo.ORPOTrainer, cfg(orpo.ORPOConfig, beta=0.4),
                     mpo.objective("orpo", lam=0.4, length_normalize=True))
    batch = equal_length_batch(len(tok), n_chosen=6, prompt_len=1, seed=4)
    assert_same(*loss_and_grads(a, batch, trl_loss(a)), *loss_and_grads(b, batch))


# ------------------------------------------------------------------------------------------------
# What the trainer runs and logs
# ------------------------------------------------------------------------------------------------


class ForwardCounter:
    def __init__(self, module):
        self.calls = 0
        module.register_forward_hook(self)

    def __call__(self, *a):
        self.calls += 1


@pytest.mark.parametrize("name,params,passes", [("simpo", {}, 1), ("ta_mpo", {}, 1), ("orpo", {}, 1),
                                                ("dpo", {}, 2), ("mpo_2s", {"phi_inv": "tsallis"}, 2)])
def test_reference_forward_only_when_needed(base, tok, rows, name, params, passes):
    t = MPOTrainer(copy.deepcopy(base), args=cfg(), train_dataset=rows, processing_class=tok, peft_config=lora(),
                   objective=mpo.objective(name, **params))
    counter = ForwardCounter(t.model.get_base_model().model)  # the transformer body, run once per forward
    batch = first_batch(t)
    loss_and_grads(t, batch)
    assert counter.calls == passes
    assert t.reference_forward_passes == passes - 1


def test_reference_free_full_finetuning_loads_no_reference(base, tok, rows):
    # DPOTrainer would load a second copy by name (and fail: this model has no name); MPOTrainer does not.
    t = MPOTrainer(copy.deepcopy(base), args=cfg(), train_dataset=rows, processing_class=tok,
                   objective=mpo.objective("cpo"))
    assert t.ref_model is None
    loss_and_grads(t, first_batch(t))
    assert t.reference_forward_passes == 0
    with pytest.raises(Exception):
        DPOTrainer(copy.deepcopy(base), args=cfg(), train_dataset=rows, processing_class=tok)


def test_ta_mpo_progress_and_logged_terms(base, tok, rows):
    t = MPOTrainer(copy.deepcopy(base), args=cfg(max_steps=4, learning_rate=1e-3), train_dataset=rows,
                   processing_class=tok, peft_config=lora(),
                   objective=mpo.objective("ta_mpo", schedule="linear", beta=0.5))
    t.train()
    logs = [h for h in t.state.log_history if "loss" in h]
    assert [h["step"] for h in logs] == [1, 2, 3, 4]
    for h in logs:
        t_now = (h["step"] - 1) / 4  # progress during the step: global_step before it / max_steps
        assert h["objective/progress"] == pytest.approx(t_now)
        assert h["objective/alpha"] == pytest.approx(t_now, abs=1e-6)  # linear schedule
        assert h["loss"] == pytest.approx((1 - t_now) * h["objective/sft"] + t_now * h["objective/po"], rel=1e-4)
        for key in ("rewards/chosen", "rewards/rejected", "rewards/accuracies", "rewards/margins",
                    "logps/chosen", "logps/rejected"):
            assert key in h


def test_conversational_data_uses_the_chat_template(base, tok):
    conv = Dataset.from_list(tiny_lm.preference_rows(8, seed=3, conversational=True))
    t = MPOTrainer(copy.deepcopy(base), args=cfg(), train_dataset=conv, processing_class=tok, peft_config=lora(),
                   objective="orpo")
    row = t.train_dataset[0]
    vocab = tok.get_vocab()
    assert row["prompt_ids"][0] == vocab["<|user|>"] and row["prompt_ids"][-1] == vocab["<|assistant|>"]
    assert row["chosen_ids"][-1] == vocab["<eos>"] and row["rejected_ids"][-1] == vocab["<eos>"]
    loss, _ = loss_and_grads(t, first_batch(t))
    assert torch.isfinite(loss)


def test_gradient_checkpointing_changes_nothing(base, tok, rows):
    args = dict(beta=0.3)
    a = MPOTrainer(copy.deepcopy(base), args=cfg(**args), train_dataset=rows, processing_class=tok, peft_config=lora(),
                   objective=mpo.objective("dpo", beta=0.3))
    b = MPOTrainer(copy.deepcopy(base), args=cfg(activation_checkpointing=True,
                                                 activation_checkpointing_kwargs={"use_reentrant": False}, **args),
                   train_dataset=rows, processing_class=tok, peft_config=lora(), objective=mpo.objective("dpo", beta=0.3))
    enable = getattr(b.model, "activation_checkpointing_enable", None)
    if enable is not None:
        enable(activation_checkpointing_kwargs={"use_reentrant": False})
    else:
        b.model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    m = b.model.get_base_model()
    assert getattr(m, "is_activation_checkpointing", None) or m.is_gradient_checkpointing
    perturb_lora(a.model, b.model)
    batch = first_batch(a)
    assert_same(*loss_and_grads(a, batch), *loss_and_grads(b, batch), tol=1e-6)


def test_loss_options_of_dpo_config_are_refused(base, tok, rows):
    with pytest.raises(ConfigError, match="loss_type"):
        MPOTrainer(copy.deepcopy(base), args=cfg(loss_type=["hinge"]), train_dataset=rows, processing_class=tok,
                   peft_config=lora(), objective="dpo")


def test_precomputed_reference_gives_the_same_loss(base, tok, rows, tmp_path):
    ref = perturbed_copy(base, seed=5)
    rows_on_disk = rows.map(lambda x: x, cache_file_name=str(tmp_path / "rows.arrow"))  # precompute caches to disk
    a = MPOTrainer(copy.deepcopy(base), ref_model=copy.deepcopy(ref), args=cfg(beta=0.2), train_dataset=rows_on_disk,
                   processing_class=tok, objective=mpo.objective("dpo", beta=0.2))
    b = MPOTrainer(copy.deepcopy(base), ref_model=copy.deepcopy(ref), args=cfg(beta=0.2, precompute_ref_log_probs=True),
                   train_dataset=rows_on_disk, processing_class=tok, objective=mpo.objective("dpo", beta=0.2))
    batch_b = first_batch(b)
    assert "ref_chosen_logps" in batch_b
    batch_a = {k: v for k, v in batch_b.items() if not k.startswith("ref_")}
    assert_same(*loss_and_grads(a, batch_a), *loss_and_grads(b, batch_b), tol=1e-5)
    assert b.reference_forward_passes == 0 and a.reference_forward_passes == 1


def test_compact_scoring_projects_only_the_completion_and_changes_nothing(base, tok, rows):
    from trl.trainer import utils as trl_utils

    assert callable(getattr(trl_utils, "_use_triton", None)), "TRL moved its compact switch: compact_scoring is a no-op"
    t = MPOTrainer(copy.deepcopy(base), args=cfg(beta=0.3), train_dataset=rows, processing_class=tok,
                   peft_config=lora(), objective=mpo.objective("dpo", beta=0.3))
    perturb_lora(t.model)
    batch = first_batch(t)
    model_kwargs = {k: v for k, v in batch.items() if k != "completion_mask"}
    labels = batch["input_ids"].masked_fill(batch["completion_mask"] == 0, -100)
    scored_rows = []
    original_apply = trl_utils._ChunkedLogProbFunction.apply

    def counting_apply(hidden, *a):
        scored_rows.append(hidden.shape[0])
        return original_apply(hidden, *a)

    def forward_backward(compact):
        t.model.train()
        t.model.zero_grad(set_to_none=True)
        with compact_scoring() if compact else contextlib.nullcontext(), \
                mock.patch.object(trl_utils._ChunkedLogProbFunction, "apply", counting_apply):
            out = t.model(**model_kwargs, labels=labels, fused_lm_head=True, use_cache=False)
        out.log_probs.sum().backward()
        grads = {n: p.grad.detach().clone() for n, p in t.model.named_parameters() if p.grad is not None}
        return out, grads

    full, full_grads = forward_backward(compact=False)
    compact, compact_grads = forward_backward(compact=True)
    positions = labels[:, 1:].numel()
    labelled = int((labels[:, 1:] != -100).sum())
    assert scored_rows == [positions, labelled] and labelled < positions  # only the completion was projected
    for field in ("log_probs", "entropy", "mean_logits"):
        torch.testing.assert_close(getattr(compact, field), getattr(full, field), rtol=1e-6, atol=1e-6)
    assert torch.equal(compact.is_top1, full.is_top1)
    assert set(compact_grads) == set(full_grads) and compact_grads
    for n in full_grads:
        torch.testing.assert_close(compact_grads[n], full_grads[n], rtol=1e-6, atol=1e-7)
    # and the trainer's own passes take the compact path: the loss, and the reference forward
    scored_rows.clear()
    with mock.patch.object(trl_utils._ChunkedLogProbFunction, "apply", counting_apply):
        t.compute_loss(t.model, batch)
    assert scored_rows == [labelled, labelled]


def test_a_chosen_only_objective_forwards_the_chosen_rows_alone(base, tok, rows):
    """SFT never reads the rejected side: its rows are not run, and the loss and every gradient are those
    of the whole batch's forward; the rejected side's metrics are left out rather than logged as zero."""
    obj = mpo.objective("sft", length_normalize=True)
    assert obj.chosen_only and not mpo.objective("cpo").chosen_only
    t = MPOTrainer(copy.deepcopy(base), args=cfg(), train_dataset=rows, processing_class=tok, peft_config=lora(),
                   objective=obj)
    perturb_lora(t.model)
    batch = first_batch(t)
    seen = []
    hook = t.model.get_base_model().model.embed_tokens.register_forward_hook(lambda m, i, o: seen.append(i[0].shape[0]))

    def whole_batch_loss(model, inputs):
        kwargs = {k: v for k, v in inputs.items() if k != "completion_mask"}
        labels = inputs["input_ids"].masked_fill(inputs["completion_mask"] == 0, -100)
        with compact_scoring():
            out = model(**kwargs, labels=labels, fused_lm_head=True, use_cache=False)
        scored = inputs["completion_mask"][:, 1:]
        chosen, _ = (out.log_probs * scored).sum(dim=1).chunk(2)
        n_chosen, _ = scored.sum(dim=1).chunk(2)
        return -(chosen / n_chosen).mean()

    try:
        got = loss_and_grads(t, batch)
        want = loss_and_grads(t, batch, loss_fn=whole_batch_loss)
    finally:
        hook.remove()
    rows_in_batch = batch["input_ids"].shape[0]
    assert seen == [rows_in_batch // 2, rows_in_batch]  # the trainer ran the chosen half only
    assert_same(*got, *want)
    logged = {k for k, v in t._metrics["train"].items() if v}
    assert {"logps/chosen", "rewards/chosen", "logits/chosen", "entropy"} <= logged
    assert not logged & {"logps/rejected", "rewards/rejected", "rewards/margins", "rewards/accuracies", "logits/rejected"}


def test_policy_forward_benchmark_compares_the_three_ways(tmp_path, capsys):
    """benchmarks/policy_forward.py on a tiny saved Llama: a line per batch, the same computation every way,
    the ratios written out; bad data refused with exit 2."""
    from conftest import benchmark_script
    from llm_helpers import save_tiny_model, write_rows

    model = save_tiny_model(tmp_path / "model")
    data = write_rows(tmp_path / "rows.jsonl", n=16)
    out = tmp_path / "forward.json"
    rc = benchmark_script("policy_forward").main(["--model", str(model), "--data", str(data), "--batch", "4",
                                                  "--batches", "2", "--rounds", "1", "--threads", "1",
                                                  "--lora-r", "4", "--json", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert printed.count("round 1 batch") == 2 and "compact / every" in printed and "shared / every" in printed
    res = json.loads(out.read_text())
    assert res["same_computation"] and res["largest_loss_difference"]["compact"] == 0.0
    assert res["shared_batches"] == {"packed": 2, "kept_in_trl_layout": 0}  # the shared way really packed
    assert "cpu_family_model" in res["machine"]  # the host recorded, as every run records it
    assert all(len(res["seconds"][w]) == 2 for w in ("every", "compact", "shared"))
    assert res["over_every"]["compact"] > 0 and res["over_every"]["shared"] > 0
    assert all(t["packed"] < t["padded"] for t in res["tokens"])  # the prompts computed once
    assert res["lowest_gradient_cosine"]["shared"] > 1 - 1e-6
    # bf16 autocast: another computation, reported by its fidelity and kept out of the exit-1 check
    rc = benchmark_script("policy_forward").main(["--model", str(model), "--data", str(data), "--batch", "4",
                                                  "--batches", "2", "--rounds", "1", "--threads", "1", "--lora-r", "4",
                                                  "--ways", "shared", "shared-bf16", "--json", str(out)])
    res = json.loads(out.read_text())
    assert rc == 0 and res["same_computation"] and "gradient cosine" in capsys.readouterr().out
    assert 0.99 < res["lowest_gradient_cosine"]["shared-bf16"] < 1 - 1e-9
    assert 0 < res["largest_sequence_log_likelihood_difference"]["shared-bf16"] < 1.0
    # a trained adapter (B != 0): what it does to the pairs' margins, each way, as a share of fp32's
    adapter = _trained_adapter(model, tmp_path / "adapter")
    rc = benchmark_script("policy_forward").main(["--model", str(model), "--data", str(data), "--batch", "4",
                                                  "--batches", "2", "--rounds", "1", "--threads", "1", "--adapter",
                                                  str(adapter), "--ways", "shared", "shared-bf16", "shared-bf16-sum-fp32",
                                                  "--json", str(out)])
    res = json.loads(out.read_text())
    assert rc == 0 and "adapter's effect on the pair margins, shared-bf16-sum-fp32" in capsys.readouterr().out
    effect = res["adapter_margin_effect"]
    assert all(len(effect[w]) == 8 for w in effect) and any(abs(v) > 1e-3 for v in effect["shared"])
    assert effect["shared-bf16"] != effect["shared-bf16-sum-fp32"]  # the sums' precision changes the forward
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"prompt": "a", "chosen": "b", "rejected": "c"}\n{not json\n')
    for data in (bad, tmp_path / "missing.jsonl"):  # refused with exit 2, the file named
        assert benchmark_script("policy_forward").main(["--model", str(model), "--data", str(data)]) == 2
        assert str(data) in capsys.readouterr().err
    # an --adapter folder without an adapter: refused with exit 2 before the model loads, the folder named
    empty = tmp_path / "empty"
    empty.mkdir()
    assert benchmark_script("policy_forward").main(["--model", str(tmp_path / "no-model"), "--data",
                                                    str(tmp_path / "rows.jsonl"), "--adapter", str(empty)]) == 2
    assert f"--adapter {empty}: no adapter_config.json" in capsys.readouterr().err


def _trained_adapter(model_dir, out):
    """A LoRA adapter (r 4, every linear layer) on the tiny model with random B: it changes the outputs."""
    from peft import get_peft_model
    from transformers import AutoModelForCausalLM

    net = get_peft_model(AutoModelForCausalLM.from_pretrained(model_dir),
                         LoraConfig(r=4, lora_alpha=8, target_modules="all-linear", lora_dropout=0.0))
    perturb_lora(net)
    net.save_pretrained(out)
    return out


def test_step_time_benchmark_times_every_trainer_and_a_second_precision(tmp_path, capsys):
    """benchmarks/llm_step_time.py on its tiny Llama: every trainer timed, the ratios printed and written,
    MPOTrainer(dpo) at the other precision beside the rest, and the host recorded."""
    from conftest import benchmark_script

    out = tmp_path / "steps.json"
    rc = benchmark_script("llm_step_time").main(["--rows", "32", "--batch", "4", "--steps", "1", "--rounds", "1",
                                                 "--hidden", "32", "--layers", "1", "--shared-prompt",
                                                 "--other-precision", "bf16", "--json", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "mpo-dpo at bf16 / at fp32" in printed and "mpo-dpo-shared at bf16 / at fp32" in printed and "flags" in printed
    res = json.loads(out.read_text())
    assert set(res["median_step_ms"]) == {"trl-dpo", "mpo-dpo", "mpo-simpo", "mpo-dpo-shared", "mpo-dpo@bf16",
                                          "mpo-dpo-shared@bf16"}
    assert res["precision"]["mpo-dpo@bf16"] == "bf16" and res["precision"]["trl-dpo"] == "fp32"
    assert all(r > 0 for r in res["other_precision_over_precision"].values()) and res["mpo_dpo_over_trl_dpo"] > 0
    assert "cpu_family_model" in res["machine"]
    assert res["reference_forward_passes"]["mpo-simpo"] == 0  # reference-free: no reference pass
    rc = benchmark_script("llm_step_time").main(["--rows", "32", "--batch", "4", "--steps", "1", "--rounds", "1",
                                                 "--hidden", "32", "--layers", "1", "--precision", "bf16",
                                                 "--lora-sum-fp32", "--json", str(out)])
    res = json.loads(out.read_text())
    assert rc == 0 and "mpo-dpo with LoRA sums in fp32 / without" in capsys.readouterr().out
    assert "mpo-dpo+sum-fp32" in res["median_step_ms"] and res["lora_sum_fp32_over_plain"] > 0
