"""``llm.shared_prompt``: one packed row per preference pair gives what TRL's padded layout gives.

* ``pack`` lays a pair out as prompt | chosen | prompt's last token again | rejected, with the positions,
  next-token labels and attention a hand-built example says, and declines batches it cannot pack;
* ``unpack`` returns per-token values to TRL's (2B, L - 1) layout;
* in float64 the packed rows give every completion token the hidden state TRL's layout gives it (to
  1e-12); MPOTrainer with ``shared_prompt=True`` gives TRL's layout's loss, gradients and metrics to the
  float32 rounding of TRL's fused head (its log-probabilities are float32), on pairs of unequal prompt
  and answer lengths, truncated ones included, with a reference and without; a batch that cannot be
  packed is trained in TRL's layout;
* the recipe key, its check against the model's attention, and ``mpo train`` with it.
"""

from __future__ import annotations

import copy
import json
import random

import pytest

import llm_helpers  # noqa: F401  (sets the offline environment)
from llm_helpers import one_torch_thread  # noqa: F401  (autouse fixture)
import tiny_lm

torch = pytest.importorskip("torch")
pytest.importorskip("trl")
from datasets import Dataset  # noqa: E402
from peft import LoraConfig  # noqa: E402
from trl import DPOConfig  # noqa: E402

import mpo  # noqa: E402
from llm.shared_prompt import pack, unpack  # noqa: E402
from llm.trainer import MPOTrainer  # noqa: E402
from mpo.errors import ConfigError  # noqa: E402

PAD = 0


def trl_batch(pairs):
    """TRL's collator layout for (prompt, chosen, rejected) token lists: chosen rows, then rejected rows,
    right-padded."""
    seqs = [(p, c) for p, c, _ in pairs] + [(p, r) for p, _, r in pairs]
    width = max(len(p) + len(a) for p, a in seqs)
    ids = torch.full((len(seqs), width), PAD)
    attention = torch.zeros((len(seqs), width), dtype=torch.long)
    completion = torch.zeros((len(seqs), width), dtype=torch.long)
    for k, (p, a) in enumerate(seqs):
        n = len(p) + len(a)
        ids[k, :n] = torch.tensor(p + a)
        attention[k, :n] = 1
        completion[k, len(p):n] = 1
    return ids, attention, completion


def test_pack_lays_out_each_pair_as_one_row():
    pairs = [([5, 6, 7], [8, 9], [10]), ([5, 6], [11], [12, 13, 14]), ([4], [15], [16])]
    ids, attention, completion = trl_batch(pairs)
    packed = pack(ids, attention, completion, pad_token_id=PAD)
    assert packed.spans == ((3, 2, 1), (2, 1, 3), (1, 1, 1))
    assert packed.input_ids.tolist() == [[5, 6, 7, 8, 9, 7, 10], [5, 6, 11, 6, 12, 13, 14], [4, 15, 4, 16, 0, 0, 0]]
    assert packed.position_ids[:, :7].tolist()[:2] == [[0, 1, 2, 3, 4, 2, 3], [0, 1, 2, 1, 2, 3, 4]]
    assert packed.position_ids[2, :4].tolist() == [0, 1, 0, 1]
    x = -100
    assert packed.shift_labels.tolist() == [[x, x, 8, 9, x, 10, x], [x, 11, x, 12, 13, 14, x], [15, x, 16, x, x, x, x]]
    sees = [[set(torch.nonzero(packed.attention_mask[i, 0, q]).flatten().tolist()) for q in range(7)]
            for i in range(3)]
    assert sees[0] == [{0}, {0, 1}, {0, 1, 2}, {0, 1, 2, 3}, {0, 1, 2, 3, 4}, {0, 1, 5}, {0, 1, 5, 6}]
    assert sees[1] == [{0}, {0, 1}, {0, 1, 2}, {0, 3}, {0, 3, 4}, {0, 3, 4, 5}, {0, 3, 4, 5, 6}]
    # a one-token prompt: the rejected part sees only its own copy of it; padding sees itself only
    assert sees[2] == [{0}, {0, 1}, {2}, {2, 3}, {4}, {5}, {6}]
    # unpack puts each label back where TRL's layout scores it: position t holds token t + 1
    back = unpack(packed, packed.shift_labels.clamp(min=0).float())
    expected = (ids[:, 1:] * completion[:, 1:]).float()
    assert back.shape == expected.shape and torch.equal(back, expected)


@pytest.mark.parametrize("what", ["other prompt", "left padding", "odd rows"])
def test_pack_declines_a_batch_without_shared_right_padded_prompts(what):
    ids, attention, completion = trl_batch([([5, 6, 7], [8, 9], [10]), ([5, 6], [11], [12, 13])])
    if what == "other prompt":
        ids[3, 1] = 9
    elif what == "left padding":
        ids[1] = torch.tensor([PAD, PAD, 5, 6, 11])
        attention[1] = torch.tensor([0, 0, 1, 1, 1])
        completion[1] = torch.tensor([0, 0, 0, 0, 1])
    else:
        ids, attention, completion = ids[:3], attention[:3], completion[:3]
    assert pack(ids, attention, completion) is None


# ------------------------------------------------------------------------------------------------
# The trainer, float64, against TRL's layout
# ------------------------------------------------------------------------------------------------

WORDS = tiny_lm.COLOURS + tiny_lm.ANIMALS


def uneven_rows(n=8, seed=3):
    """Prompts of 2-9 words, answers of 1-12: padding in every batch, and truncation at a short max_length."""
    rng = random.Random(seed)
    def words(lo, hi):
        return " ".join(rng.choices(WORDS, k=rng.randint(lo, hi)))

    # the answers start with a space, so that the prompt's tokens are a prefix of prompt + answer's
    return [{"prompt": words(2, 9), "chosen": " " + words(1, 12), "rejected": " " + words(1, 12)} for _ in range(n)]


@pytest.fixture(scope="module")
def tok():
    return tiny_lm.tiny_tokenizer()


@pytest.fixture(scope="module")
def base(tok):
    return tiny_lm.tiny_llama(tok, seed=0).double()


def trainer(base, tok, objective, shared, max_length=64, perturb=True, **kw):
    cfg = DPOConfig(output_dir="/tmp/mpo-test-unused", per_device_train_batch_size=8, max_steps=2, bf16=False,
                    report_to="none", save_strategy="no", use_cpu=True, disable_dropout=True,
                    activation_checkpointing=False, max_length=max_length, **kw)
    lora = LoraConfig(r=4, lora_alpha=8, target_modules="all-linear", lora_dropout=0.0)
    t = MPOTrainer(copy.deepcopy(base), args=cfg, train_dataset=Dataset.from_list(uneven_rows()),
                   processing_class=tok, peft_config=lora, objective=objective, shared_prompt=shared)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():  # LoRA B away from zero, so the policy differs from the reference
        for name, p in t.model.named_parameters():
            if "lora_B" in name and perturb:
                p.copy_(torch.randn(p.shape, generator=g, dtype=p.dtype) * 0.05)
    return t


def loss_and_grads(t, batch):
    t.model.train()
    t.model.zero_grad(set_to_none=True)
    loss = t.compute_loss(t.model, batch)
    loss.backward()
    return loss.detach(), {n: p.grad.detach().clone() for n, p in t.model.named_parameters() if p.grad is not None}


@pytest.mark.parametrize("objective,max_length", [(mpo.objective("dpo", beta=0.2), 64),
                                                  (mpo.objective("simpo"), 64),
                                                  (mpo.objective("ta_mpo"), 12)])  # 12: answers truncated
def test_shared_prompt_trains_what_trls_layout_trains(base, tok, objective, max_length):
    padded = trainer(base, tok, objective, shared=False, max_length=max_length)
    shared = trainer(base, tok, objective, shared=True, max_length=max_length)
    batch = next(iter(padded.get_train_dataloader()))
    mask = batch["attention_mask"]
    assert (mask.sum(1) < mask.shape[1]).any()  # padding in the batch
    l0, g0 = loss_and_grads(padded, batch)
    l1, g1 = loss_and_grads(shared, batch)
    forwards = 2 if objective.needs_reference else 1  # the reference forward is packed too
    assert shared.shared_prompt_batches == [forwards, 0] and padded.shared_prompt_batches == [0, 0]
    assert abs(l0.item() - l1.item()) <= 1e-6 * max(1.0, abs(l0.item()))
    assert set(g0) == set(g1) and g0
    scale = max(g.abs().max().item() for g in g0.values())
    assert scale > 1e-4 and all(torch.isfinite(g).all() for g in g1.values())
    assert max((g0[n] - g1[n]).abs().max().item() for n in g0) <= 1e-6 * scale
    for key in ("logps/chosen", "logps/rejected", "entropy", "logits/chosen", "mean_token_accuracy"):
        assert shared._metrics["train"][key][-1] == pytest.approx(padded._metrics["train"][key][-1], rel=1e-6, abs=1e-9)

    # the backbone itself, before the float32 head: the same hidden state for every completion token
    backbone = padded.model.get_base_model().model
    with torch.no_grad():
        h_padded = backbone(input_ids=batch["input_ids"], attention_mask=batch["attention_mask"]).last_hidden_state
        packed = pack(batch["input_ids"], batch["attention_mask"], batch["completion_mask"], tok.pad_token_id)
        h_packed = backbone(input_ids=packed.input_ids, position_ids=packed.position_ids,
                            attention_mask=packed.attention_mask).last_hidden_state
    scored = batch["completion_mask"][:, 1:].bool()
    assert h_packed.dtype == torch.float64 and int(scored.sum()) > 0
    torch.testing.assert_close(unpack(packed, h_packed)[scored], h_padded[:, :-1][scored], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("precompute", [False, True])
def test_the_reference_runs_in_the_policys_layout(base, tok, precompute):
    """At the start (LoRA B = 0) the policy is the reference: DPO's margin is exactly zero with the
    reference computed on the fly, and zero to float32 rounding when TRL precomputed it at init (its
    batches are other ones, so the float32 head rounds other row blocks)."""
    t = trainer(base, tok, mpo.objective("dpo", beta=0.2), shared=True, perturb=False,
                precompute_ref_log_probs=precompute)
    batch = next(iter(t.get_train_dataloader()))
    assert ("ref_chosen_logps" in batch) == precompute
    t.compute_loss(t.model, batch)
    m = t._metrics["train"]
    if precompute:
        assert abs(m["rewards/margins"][-1]) <= 1e-6 and abs(m["rewards/chosen"][-1]) <= 1e-6
    else:
        assert m["rewards/margins"][-1] == 0.0 and m["rewards/chosen"][-1] == 0.0
    assert t.shared_prompt_batches[1] == 0 and t.shared_prompt_batches[0] >= 2


def test_a_batch_that_cannot_be_packed_is_trained_in_trls_layout(base, tok):
    t = trainer(base, tok, mpo.objective("cpo"), shared=True)
    batch = next(iter(t.get_train_dataloader()))
    half = batch["input_ids"].shape[0] // 2
    batch["input_ids"][half, 0] = tok.convert_tokens_to_ids(tiny_lm.ANIMALS[0])  # pair 0's prompts differ now
    reference = trainer(base, tok, mpo.objective("cpo"), shared=False)
    l0, _ = loss_and_grads(reference, batch)
    l1, _ = loss_and_grads(t, batch)
    assert t.shared_prompt_batches == [0, 1] and l1.item() == pytest.approx(l0.item(), rel=1e-12)


def test_shared_prompt_needs_an_attention_that_takes_a_mask(base, tok, tmp_path):
    from llm.recipe import load_recipe
    from llm_helpers import save_tiny_model, tiny_recipe, write_recipe, write_rows

    model = copy.deepcopy(base)
    model.config._attn_implementation = "flash_attention_2"
    cfg = DPOConfig(output_dir=str(tmp_path), report_to="none", use_cpu=True, activation_checkpointing=False)
    with pytest.raises(ConfigError, match="shared_prompt"):
        MPOTrainer(model, args=cfg, train_dataset=Dataset.from_list(uneven_rows()), processing_class=tok,
                   peft_config=LoraConfig(r=4, target_modules="all-linear"), objective="simpo", shared_prompt=True)
    r = tiny_recipe(save_tiny_model(tmp_path / "m"), write_rows(tmp_path / "d.jsonl", n=8), tmp_path / "out",
                    {"name": "simpo"}, [{"name": "po", "kind": "po", "max_steps": 1}],
                    model={"attn_implementation": "flash_attention_2"}, training={"shared_prompt": True})
    with pytest.raises(ConfigError, match=r"training\.shared_prompt.*attn_implementation"):
        load_recipe(write_recipe(tmp_path / "r.yaml", r)).plan()


def test_mpo_train_with_shared_prompt_gives_the_same_run(tmp_path):
    """The recipe key end to end: two steps of DPO on uneven rows, with and without it, the same loss."""
    import llm
    from llm_helpers import save_tiny_model, tiny_recipe, write_recipe

    model = save_tiny_model(tmp_path / "m")
    data = tmp_path / "d.jsonl"
    data.write_text("".join(json.dumps(row) + "\n" for row in uneven_rows(16)))
    losses = {}
    for shared in (False, True):
        r = tiny_recipe(model, data, tmp_path / f"out-{shared}", {"name": "dpo", "params": {"beta": 0.1}},
                        [{"name": "po", "kind": "po", "max_steps": 2}], model={"is_sft_checkpoint": True},
                        training={"shared_prompt": shared, "logging_steps": 1})
        run = llm.train(write_recipe(tmp_path / f"r-{shared}.yaml", r))
        resolved = (run / "resolved_recipe.yaml").read_text()
        assert f"shared_prompt: {str(shared).lower()}" in resolved
        lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
        losses[shared] = [(x["loss"], x["logps/chosen"], x["grad_norm"]) for x in lines if "loss" in x]
    assert len(losses[True]) == 2
    for got, want in zip(losses[True], losses[False]):
        assert got == pytest.approx(want, rel=1e-5)
