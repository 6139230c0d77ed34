"""llm.reference: reference log-likelihoods computed once per dataset and given to runs as columns."""

from __future__ import annotations

import json

import pytest

import llm_helpers as H
from llm_helpers import one_torch_thread  # noqa: F401  (autouse fixture)

pytest.importorskip("trl")

from mpo.errors import InputError  # noqa: E402


def _recipe(tmp_path, data, out, objective=None, **extra):
    model = H.save_tiny_model(tmp_path / "model")
    return H.write_recipe(tmp_path / f"{out}.yaml", H.tiny_recipe(
        model, data, tmp_path / out, objective or {"name": "dpo", "params": {"beta": 0.1}},
        [{"name": "po", "kind": "po", "max_steps": 4, "learning_rate": 1e-3}],
        model={"name_or_path": str(model), "dtype": "float32", "is_sft_checkpoint": True}, **extra))


def test_shared_reference_trains_the_same_weights_without_a_reference_pass(tmp_path):
    from safetensors.numpy import load_file

    from llm.reference import precompute
    from llm.runner import train

    data = H.write_rows(tmp_path / "pairs.jsonl", n=24)
    recipe = _recipe(tmp_path, data, "own")
    info = precompute(recipe, [], data, tmp_path / "pairs.ref.jsonl")
    rows = [json.loads(x) for x in (tmp_path / "pairs.ref.jsonl").read_text().splitlines()]
    assert info["rows"] == 24 == len(rows) and all(r["ref_chosen_logps"] < 0 for r in rows)
    own = train(recipe)
    shared = train(recipe, [f"data.train.0.name={tmp_path / 'pairs.ref.jsonl'}", f"output_dir={tmp_path / 'shared'}"])
    done = [json.loads((d / "stages" / "0-po" / "DONE").read_text()) for d in (own, shared)]
    assert done[0]["reference_forward_passes"] == 4 and done[1]["reference_forward_passes"] == 0
    a, b = (load_file(str(d / "adapter" / "adapter_model.safetensors")) for d in (own, shared))
    assert a.keys() == b.keys()
    for k in a:
        assert abs(a[k] - b[k]).max() < 1e-5, k  # the same training, up to float rounding of the summed logps


def test_reference_columns_must_come_in_pairs_and_be_finite(tmp_path):
    from llm.runner import train

    rows = [json.loads(x) for x in H.write_rows(tmp_path / "p.jsonl", n=8).read_text().splitlines()]
    for name, patch, message in (("one", {"ref_chosen_logps": -3.0}, "but not 'ref_rejected_logps'"),
                                 ("text", {"ref_chosen_logps": "x", "ref_rejected_logps": -2.0}, "row 0: ref_chosen_logps")):
        path = tmp_path / f"{name}.jsonl"
        path.write_text("".join(json.dumps({**r, **patch}) + "\n" for r in rows))
        with pytest.raises(InputError, match=message):
            train(_recipe(tmp_path, path, f"run-{name}"))
        assert not (tmp_path / f"run-{name}" / "DONE").exists()


def test_the_signature_tells_apart_what_changes_the_log_likelihoods(tmp_path):
    """Runs share reference log-likelihoods only where they would compute the same ones: the layout and
    the precision change their last digits, the objective and the learning rate do not."""
    from llm.recipe import load_recipe
    from llm.reference import signature

    recipe = _recipe(tmp_path, H.write_rows(tmp_path / "pairs.jsonl", n=4), "sig")
    base = signature(load_recipe(recipe))
    assert signature(load_recipe(recipe, ["objective.name=ipo", "objective.params={}",
                                          "stages.0.learning_rate=0.1"])) == base
    for change in ("training.precision=bf16", "training.shared_prompt=true", "training.max_length=7"):
        assert signature(load_recipe(recipe, [change])) != base, change
    # LoRA's sums in fp32 change the log-likelihoods only under autocast
    assert signature(load_recipe(recipe, ["training.precision=fp32", "training.lora_sum_fp32=true"])) == \
        signature(load_recipe(recipe, ["training.precision=fp32"]))
    bf16 = signature(load_recipe(recipe, ["training.precision=bf16"]))
    assert signature(load_recipe(recipe, ["training.precision=bf16", "training.lora_sum_fp32=true"])) != bf16
