"""End to end on CPU: recipes train a tiny Llama (built and saved in the test) on a learnable synthetic
preference, one-step (TA-MPO, conversational data in the dpo-mix-7k layout) and two-step (SFT, then DPO
against the SFT model); the loss falls, preference accuracy rises, the run folder holds what
``mpo eval generate --run`` reads, the adapter reloads and generates, and an interrupted run resumes
from its last checkpoint to the same weights as an uninterrupted one."""

from __future__ import annotations

import json
import math

import pytest

import llm_helpers as H
from llm_helpers import one_torch_thread  # noqa: F401  (autouse fixture)
import tiny_lm

torch = pytest.importorskip("torch")
pytest.importorskip("trl")

import llm  # noqa: E402
from mpo.cli import main  # noqa: E402
from mpo.errors import ConfigError  # noqa: E402


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("llm")
    return {
        "dir": d,
        "model": H.save_tiny_model(d / "tiny-llama"),
        "plain": H.write_rows(d / "prefs.jsonl", n=64, seed=0),
        "conv": H.write_implicit_prompt_rows(d / "prefs-conv.jsonl", n=64, seed=1),
    }


def metrics(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def stage_logs(run_dir, stage):
    return [m for m in metrics(run_dir) if m["stage"] == stage and "loss" in m]


def check_run_folder(run_dir, model_dir, objective_name, stages, processes=1):
    assert (run_dir / "DONE").exists()
    info = json.loads((run_dir / "run.json").read_text())
    assert info["status"] == "done" and info["processes"] == processes
    assert info["model"] == {"name_or_path": str(model_dir), "revision": None, "trust_remote_code": False,
                             "dtype": "float32", "load_in_4bit": False}
    assert info["tokenizer"]["name_or_path"] == str(model_dir)
    assert info["tokenizer"]["chat_template"] == tiny_lm.CHAT_TEMPLATE
    assert info["versions"]["trl"] and info["versions"]["torch"] and "git_commit" in info and info["seed"] == 0
    resolved = (run_dir / "resolved_recipe.yaml").read_text()
    assert f"name_or_path: {model_dir}" in resolved and f"name: {objective_name}" in resolved
    assert "prefs" in resolved  # the dataset names
    assert (run_dir / "adapter" / "adapter_config.json").is_file()
    assert (run_dir / "adapter" / "adapter_model.safetensors").is_file()
    assert (run_dir / "tokenizer" / "tokenizer_config.json").is_file()
    for i, s in enumerate(stages):
        sdir = run_dir / "stages" / f"{i}-{s}"
        assert (sdir / "DONE").exists() and (sdir / "adapter" / "adapter_config.json").is_file()
        assert any(p.name.startswith("checkpoint-") for p in (sdir / "checkpoints").iterdir())
    assert not list(run_dir.glob(".*tmp*"))  # nothing half-written left behind
    return info


def preference_margin(model, tok, rows):
    """Mean of log pi(chosen) - log pi(rejected) over rows (plain-text format)."""
    out = []
    with torch.no_grad():
        for r in rows:
            lp = []
            for completion in (r["chosen"], r["rejected"]):
                p = tok(r["prompt"])["input_ids"]
                ids = torch.tensor([p + tok(completion + "<eos>")["input_ids"]])
                logits = model(input_ids=ids).logits[0, :-1].log_softmax(-1)
                tgt = ids[0, 1:]
                lp.append(logits[torch.arange(len(tgt)), tgt][len(p) - 1:].sum().item())
            out.append(lp[0] - lp[1])
    return sum(out) / len(out)


@pytest.mark.slow
def test_one_step_recipe_ta_mpo_on_conversations(work, tmp_path, capsys):
    out = tmp_path / "ta-mpo"
    recipe = H.tiny_recipe(work["model"], work["conv"], out,
                           {"name": "ta_mpo", "params": {"beta": 2.0, "schedule": "linear", "length_normalize": True}},
                           [{"name": "po", "kind": "po", "epochs": 4, "learning_rate": 3e-3}],
                           data={"train": [{"name": str(work["conv"]), "columns": {"prompt": None}}]},
                           tokenizer={"chat_template": "model"})
    path = H.write_recipe(tmp_path / "one-step.yaml", recipe)
    assert main(["train", str(path)]) == 0  # the CLI path
    assert f"run folder: {out}" in capsys.readouterr().out
    info = check_run_folder(out, work["model"], "ta_mpo", ["po"])
    logs = stage_logs(out, "po")
    assert len(logs) >= 5
    first, last = logs[0], logs[-1]
    assert last["loss"] < first["loss"] - 0.5
    assert last["objective/sft"] < first["objective/sft"] and last["objective/po"] < first["objective/po"]
    assert last["rewards/accuracies"] > first["rewards/accuracies"] + 0.2 and last["rewards/accuracies"] >= 0.9
    assert first["objective/alpha"] < 0.2 < 0.7 < last["objective/alpha"]  # a(t) = t moves from SFT to PO
    done = json.loads((out / "stages" / "0-po" / "DONE").read_text())
    assert done["reference_forward_passes"] == 0  # reference-free: no reference pass was run
    assert info["objectives"]["po"]["name"] == "ta_mpo"

    # reload and generate with the chat template
    model, tok = llm.load_trained(out)
    prompt = tok.apply_chat_template([{"role": "user", "content": "please name a colour"}], tokenize=False,
                                     add_generation_prompt=True)
    ids = tok(prompt, return_tensors="pt")
    gen = model.generate(**ids, max_new_tokens=6, do_sample=False, pad_token_id=tok.pad_token_id)
    text = tok.decode(gen[0, ids["input_ids"].shape[1]:])
    words = text.replace("<eos>", " ").split()
    assert words[:3] == ["my", "answer", "is"] and words[3] in tiny_lm.COLOURS, text


@pytest.mark.slow
def test_two_step_recipe_sft_then_dpo_and_resume(work, tmp_path):
    def recipe(out, callbacks_stop=None):
        return H.tiny_recipe(work["model"], work["plain"], out, {"name": "dpo", "params": {"beta": 0.5}},
                             [{"name": "sft", "kind": "sft", "epochs": 2, "learning_rate": 3e-3},
                              {"name": "po", "kind": "po", "epochs": 2, "learning_rate": 3e-3,
                               "training": {"logging_steps": 1}}])

    # -- an uninterrupted run
    full = tmp_path / "full"
    path = H.write_recipe(tmp_path / "two-step.yaml", recipe(full))
    run_dir = llm.train(path)
    assert run_dir == full
    info = check_run_folder(full, work["model"], "dpo", ["sft", "po"])
    assert [s["name"] for s in info["stages"]] == ["sft", "po"]
    sft, po = stage_logs(full, "sft"), stage_logs(full, "po")
    assert sft[-1]["loss"] < sft[0]["loss"] - 0.3 and sft[-1]["logps/chosen"] > sft[0]["logps/chosen"]
    # the PO stage's reference is the SFT model: at its first step policy == reference, so the loss is log 2
    assert po[0]["loss"] == pytest.approx(math.log(2), abs=1e-5) and po[0]["rewards/margins"] == pytest.approx(0, abs=1e-5)
    assert po[-1]["loss"] < 0.3 and po[-1]["rewards/accuracies"] >= 0.9
    assert json.loads((full / "stages" / "1-po" / "DONE").read_text())["reference_forward_passes"] > 0
    assert json.loads((full / "stages" / "0-sft" / "DONE").read_text())["reference_forward_passes"] == 0

    model, tok = llm.load_trained(full)
    held_out = tiny_lm.preference_rows(16, seed=99)
    assert preference_margin(model, tok, held_out) > 1.0
    base = model.get_base_model()
    with model.disable_adapter():
        assert preference_margin(base, tok, held_out) < 0.5

    # -- the same recipe interrupted in the PO stage, after its checkpoint at step 10, then resumed
    from transformers import TrainerCallback

    class Stop(Exception):
        pass

    class StopAt(TrainerCallback):
        def on_step_end(self, args, state, control, **kw):
            if args.run_name.endswith("/po") and state.global_step == 12:
                raise Stop

    cut = tmp_path / "cut"
    path = H.write_recipe(tmp_path / "two-step-cut.yaml", recipe(cut))
    with pytest.raises(Stop):
        llm.train(path, callbacks=[StopAt()])
    assert not (cut / "DONE").exists() and not (cut / "adapter").exists()
    assert json.loads((cut / "run.json").read_text())["status"] == "running"
    assert (cut / "stages" / "0-sft" / "DONE").exists() and not (cut / "stages" / "1-po" / "DONE").exists()
    assert (cut / "stages" / "1-po" / "checkpoints" / "checkpoint-10" / "trainer_state.json").exists()
    class CountSteps(TrainerCallback):
        steps = []

        def on_step_end(self, args, state, control, **kw):
            self.steps.append((args.run_name, state.global_step))

    counter = CountSteps()
    llm.train(path, callbacks=[counter])  # resumes: skips the finished SFT stage, continues PO from checkpoint-10
    assert [s for _, s in counter.steps] == list(range(11, 17)) and {n for n, _ in counter.steps} == {f"{cut.name}/po"}
    check_run_folder(cut, work["model"], "dpo", ["sft", "po"])
    steps = [m["step"] for m in stage_logs(cut, "po")]
    assert steps == sorted(set(steps)) == [m["step"] for m in stage_logs(full, "po")]  # no step logged twice
    from safetensors.torch import load_file

    a = load_file(full / "adapter" / "adapter_model.safetensors")
    b = load_file(cut / "adapter" / "adapter_model.safetensors")
    assert a.keys() == b.keys()
    assert max((a[k] - b[k]).abs().max().item() for k in a) < 1e-5
    for x, y in zip(stage_logs(full, "po"), stage_logs(cut, "po")):
        assert x["loss"] == pytest.approx(y["loss"], abs=1e-5)

    # a finished run is left alone; another recipe cannot write into it
    assert llm.train(path) == cut
    other = recipe(cut)
    other["objective"]["params"]["beta"] = 0.1
    with pytest.raises(ConfigError, match="holds a run of a different recipe"):
        llm.train(H.write_recipe(tmp_path / "other.yaml", other))


def test_unknown_training_arguments_fail_before_loading(work, tmp_path):
    recipe = H.tiny_recipe(work["model"], work["plain"], tmp_path / "x", {"name": "cpo"}, [{"name": "po"}],
                           training={"extra": {"warmup_ratioo": 0.1}})
    with pytest.raises(ConfigError, match="training.extra.warmup_ratioo: not a DPOConfig/TrainingArguments field"):
        llm.train(H.write_recipe(tmp_path / "x.yaml", recipe))
    assert not (tmp_path / "x").exists()


def test_conversational_data_without_template_is_refused(work, tmp_path):
    from transformers import AutoTokenizer

    tok = AutoTokenizer.from_pretrained(work["model"])
    tok.chat_template = None
    bare = tmp_path / "bare-tok"
    tok.save_pretrained(bare)
    recipe = H.tiny_recipe(work["model"], work["conv"], tmp_path / "y", {"name": "cpo"}, [{"name": "po"}],
                           data={"train": [{"name": str(work["conv"]), "columns": {"prompt": None}}]},
                           tokenizer={"name_or_path": str(bare)})
    with pytest.raises(ConfigError, match="tokenizer.chat_template: the data is conversational"):
        llm.train(H.write_recipe(tmp_path / "y.yaml", recipe))


def test_data_mixing_and_columns(work, tmp_path):
    from llm.data import build_split
    from llm.recipe import DatasetSpec, ColumnsSpec

    renamed = tmp_path / "renamed.jsonl"
    with open(renamed, "w") as f:
        for r in tiny_lm.preference_rows(20, seed=5):
            f.write(json.dumps({"question": r["prompt"], "good": r["chosen"], "bad": r["rejected"], "x": 1}) + "\n")
    ds = build_split([DatasetSpec(str(work["plain"]), fraction=0.25),
                      DatasetSpec(str(renamed), columns=ColumnsSpec("question", "good", "bad"))], seed=0)
    assert len(ds) == 16 + 20 and ds.column_names == ["prompt", "chosen", "rejected"]
    again = build_split([DatasetSpec(str(work["plain"]), fraction=0.25),
                         DatasetSpec(str(renamed), columns=ColumnsSpec("question", "good", "bad"))], seed=0)
    assert ds["chosen"] == again["chosen"]  # reproducible from (recipe, seed)
    conv = build_split([DatasetSpec(str(work["conv"]), columns=ColumnsSpec(prompt=None))], seed=0)
    row = conv[0]
    assert row["prompt"][0]["role"] == "user" and row["chosen"][0]["role"] == "assistant" and len(row["chosen"]) == 1
    from mpo.errors import InputError

    with pytest.raises(InputError, match="no column 'good'"):
        build_split([DatasetSpec(str(work["plain"]), columns=ColumnsSpec("prompt", "good", "bad"))], seed=0)


@pytest.mark.slow
@pytest.mark.parametrize("shared_prompt", [False, True])
def test_two_processes_ddp_on_cpu(work, tmp_path, shared_prompt):
    """torchrun with 2 CPU processes (DDP over gloo): each sees half of every batch, one run folder is
    written once, by the main process; also with each process packing its pairs (shared_prompt)."""
    import os
    import subprocess
    import sys

    out = tmp_path / "ddp"
    recipe = H.tiny_recipe(work["model"], work["plain"], out, {"name": "dpo", "params": {"beta": 0.5}},
                           [{"name": "sft", "kind": "sft", "epochs": 1, "learning_rate": 3e-3},
                            {"name": "po", "kind": "po", "epochs": 1, "learning_rate": 3e-3}],
                           training={"per_device_train_batch_size": 4, "shared_prompt": shared_prompt})
    path = H.write_recipe(tmp_path / "ddp.yaml", recipe)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(H.ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "-m", "mpo.cli",
                          "train", str(path)], env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.count("run folder:") == 1
    check_run_folder(out, work["model"], "dpo", ["sft", "po"], processes=2)
    for stage in ("0-sft", "1-po"):
        assert json.loads((out / "stages" / stage / "DONE").read_text())["global_step"] == 64 // (2 * 4)
    steps = [(m["stage"], m["step"]) for m in metrics(out)]
    assert len(steps) == len(set(steps))  # each log line written once


def test_accelerate_launch_configs_parse():
    from accelerate.commands.config.config_args import load_config_from_file

    folder = H.ROOT / "recipes" / "accelerate"
    kinds = {p.stem: str(load_config_from_file(str(p)).distributed_type) for p in folder.glob("*.yaml")}
    assert kinds == {"single_gpu": "DistributedType.NO", "ddp": "DistributedType.MULTI_GPU",
                     "fsdp": "DistributedType.FSDP", "deepspeed_zero3": "DistributedType.DEEPSPEED"}


@pytest.mark.slow
def test_full_finetuning_two_step(work, tmp_path):
    """peft: null trains every weight; the PO stage's reference is a frozen copy of the SFT model."""
    out = tmp_path / "full-ft"
    recipe = H.tiny_recipe(work["model"], work["plain"], out, {"name": "dpo", "params": {"beta": 0.5}},
                           [{"name": "sft", "kind": "sft", "epochs": 1, "learning_rate": 1e-3},
                            {"name": "po", "kind": "po", "epochs": 1, "learning_rate": 1e-3,
                             "training": {"logging_steps": 1}}], peft=None,
                           data={"train": [{"name": str(work["plain"])}],
                                 "eval": [{"name": str(work["plain"]), "fraction": 0.25}]},
                           training={"eval_steps": 4})
    llm.train(H.write_recipe(tmp_path / "full.yaml", recipe))
    done = json.loads((out / "stages" / "1-po" / "DONE").read_text())
    assert done["eval"]["eval_rewards/accuracies"] >= 0.5 and "eval_loss" in done["eval"]
    assert any("eval_loss" in m and m["stage"] == "po" for m in metrics(out))
    assert (out / "DONE").exists() and (out / "model" / "config.json").is_file() and not (out / "adapter").exists()
    assert json.loads((out / "run.json").read_text())["weights"] == "model"
    po = stage_logs(out, "po")
    assert po[0]["loss"] == pytest.approx(math.log(2), abs=1e-5)  # reference == the SFT model
    assert po[-1]["loss"] < po[0]["loss"]
    model, tok = llm.load_trained(out)
    assert preference_margin(model, tok, tiny_lm.preference_rows(8, seed=98)) > 0


def test_four_bit_loading_needs_bitsandbytes(monkeypatch):
    import importlib.util

    from llm.model import quantization_config
    from llm.recipe import ModelSpec

    assert quantization_config(ModelSpec("x")) is None
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "bitsandbytes" else real(name, *a))
    with pytest.raises(ConfigError, match="model.load_in_4bit: needs the bitsandbytes package"):
        quantization_config(ModelSpec("x", load_in_4bit=True))


@pytest.mark.parametrize("flags, warned", [(set(), True), ({"avx2", "avx512_bf16"}, False), ({"amx_bf16"}, False)])
def test_bf16_on_a_cpu_without_bf16_instructions_is_flagged(monkeypatch, caplog, flags, warned):
    """bf16 autocast on a CPU is fast only with bf16 instructions; without them the run says it may be
    slower than fp32 and names the key. fp32 stages and stages on a GPU are not flagged."""
    from types import SimpleNamespace

    import mpo.provenance
    from llm.runner import warn_if_bf16_is_emulated

    monkeypatch.setattr(mpo.provenance, "cpu_flags", lambda info=None: flags)
    r = SimpleNamespace(stage_dir_name=lambda i: ["0-sft", "1-po", "2-po"][i])
    configs = [SimpleNamespace(bf16=True, device=torch.device("cpu")), SimpleNamespace(bf16=False, device=torch.device("cpu")),
               SimpleNamespace(bf16=True, device=torch.device("meta"))]
    with caplog.at_level("WARNING", logger="llm"):
        warn_if_bf16_is_emulated(r, configs)
    messages = [m for m in caplog.messages if "bf16" in m]
    assert bool(messages) == warned
    if warned:
        assert messages[0].startswith("0-sft:") and "training.precision=fp32" in messages[0]


@pytest.mark.parametrize("precompute, sum_fp32", [(False, False), (True, False), (False, True), (True, True)])
def test_bf16_trains_under_autocast_with_its_reference_in_bf16_too(work, tmp_path, precompute, sum_fp32):
    """training.precision bf16 on a CPU: the steps run under bf16 autocast (the losses leave fp32's after
    the first step) with fp32 adapter weights, and the reference log-likelihoods, on the fly or precomputed,
    come from the same bf16 forward: at the first step the policy is its reference and DPO's loss is log 2.
    With training.lora_sum_fp32 the same holds (the reference runs through the same hooked layers)."""
    from safetensors.torch import load_file

    def run(precision):
        out = tmp_path / f"{precision}-{precompute}"
        r = H.tiny_recipe(work["model"], work["plain"], out, {"name": "dpo", "params": {"beta": 0.1}},
                          [{"name": "po", "kind": "po", "max_steps": 3, "learning_rate": 3e-3}],
                          model={"name_or_path": str(work["model"]), "dtype": "float32", "is_sft_checkpoint": True},
                          training={"precision": precision, "logging_steps": 1, "shared_prompt": True,
                                    "precompute_ref_log_probs": precompute, "lora_sum_fp32": sum_fp32})
        llm.train(H.write_recipe(tmp_path / f"{precision}-{precompute}.yaml", r), show_progress=False)
        weights = load_file(str(out / "adapter" / "adapter_model.safetensors"))
        assert all(w.dtype == torch.float32 for w in weights.values())
        return [m["loss"] for m in stage_logs(out, "po")]

    fp32, bf16 = run("fp32"), run("bf16")
    assert len(fp32) == len(bf16) == 3
    assert abs(fp32[0] - math.log(2)) < 1e-6
    assert abs(bf16[0] - math.log(2)) < (1e-6 if not precompute else 2e-3)  # precomputed: other batch shapes
    assert bf16[1:] != fp32[1:] and all(abs(a - b) < 0.05 for a, b in zip(bf16, fp32))
