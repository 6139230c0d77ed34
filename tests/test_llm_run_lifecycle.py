"""A run's lifecycle on a tiny Llama: a non-finite loss or gradient norm stops it at that step and marks
it failed (never DONE, never resumed as if fine); a resumed stage reports the whole stage exactly as an
uninterrupted one does; a finished run returns before the training stack is imported."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

import llm_helpers as H
from llm_helpers import one_torch_thread  # noqa: F401  (autouse fixture)

torch = pytest.importorskip("torch")
pytest.importorskip("trl")

import llm  # noqa: E402
from mpo.errors import NonFiniteError  # noqa: E402
from mpo.cli import main  # noqa: E402
from mpo.errors import ConfigError, InputError  # noqa: E402


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("llm-life")
    return {"dir": d, "model": H.save_tiny_model(d / "tiny-llama"), "plain": H.write_rows(d / "prefs.jsonl", n=24)}


def recipe(work, out, objective=None, **stage):
    """One DPO stage on a model taken as SFT-tuned: it runs reference passes (counted) every step."""
    r = H.tiny_recipe(work["model"], work["plain"], out, objective or {"name": "dpo", "params": {"beta": 0.5}},
                      [{"name": "po", "kind": "po", "max_steps": 6, "learning_rate": 3e-3,
                        "training": {"logging_steps": 1, "save_steps": 3}, **stage}])
    r["model"]["is_sft_checkpoint"] = True
    r["training"]["per_device_train_batch_size"] = 4
    return r


def _nan_after(monkeypatch, calls: int):
    """Make the objective's loss NaN from its ``calls``-th training call on (an injected divergence)."""
    import mpo

    cls = type(mpo.objective("dpo"))
    real = cls.terms
    seen = {"n": 0}

    def terms(self, batch):
        out = dict(real(self, batch))
        if torch.is_grad_enabled():
            seen["n"] += 1
            if seen["n"] >= calls:
                out["loss"] = out["loss"] * float("nan")
        return out

    monkeypatch.setattr(cls, "terms", terms)


def test_non_finite_loss_stops_the_run_and_marks_it_failed(work, tmp_path, monkeypatch, capsys):
    out = tmp_path / "nan"
    path = H.write_recipe(tmp_path / "nan.yaml", recipe(work, out))
    _nan_after(monkeypatch, 3)
    assert main(["train", str(path)]) == 2
    err = capsys.readouterr().err
    assert "stage nan/po, step 3 of 6: the loss is not finite (nan" in err and "Lower the stage's learning_rate" in err
    assert "Traceback" not in err
    assert not (out / "DONE").exists() and not (out / "adapter").exists()
    assert not (out / "stages" / "0-po" / "DONE").exists()
    failed = json.loads((out / "FAILED").read_text())
    assert failed["stage"] == "po" and failed["step"] == 3 and "not finite" in failed["reason"]
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "failed" and info["failure"]["step"] == 3
    logged = [m["step"] for m in map(json.loads, (out / "metrics.jsonl").read_text().splitlines()) if "loss" in m]
    assert logged == [1, 2]  # nothing of the bad step was logged as 0.0
    # a rerun neither resumes it nor takes it for finished; evaluation refuses it too
    monkeypatch.undo()
    with pytest.raises(ConfigError, match="FAILED: this run failed .*delete"):
        llm.train(path)
    from eval.generate import spec_from_run

    with pytest.raises(InputError, match="the training run failed"):
        spec_from_run(out)


def test_non_finite_gradient_norm_stops_before_the_update(work, tmp_path, monkeypatch):
    from transformers import Trainer

    real = Trainer._get_grad_norm
    calls = {"n": 0}

    def grad_norm(self, model, grad_norm=None):
        calls["n"] += 1
        g = real(self, model, grad_norm=grad_norm)
        return float("inf") if calls["n"] == 2 else g

    monkeypatch.setattr(Trainer, "_get_grad_norm", grad_norm)
    out = tmp_path / "inf"
    with pytest.raises(NonFiniteError, match=r"stage inf/po, step 2 of 6: the gradient norm is not finite \(inf\)"):
        llm.train(H.write_recipe(tmp_path / "inf.yaml", recipe(work, out)))
    assert json.loads((out / "FAILED").read_text())["step"] == 2 and not (out / "DONE").exists()


def _lines(run_dir):
    return [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_resumed_stage_reports_the_whole_stage(work, tmp_path):
    from transformers import TrainerCallback

    full = tmp_path / "full"
    llm.train(H.write_recipe(tmp_path / "full.yaml", recipe(work, full)))

    class Stop(Exception):
        pass

    class StopAt(TrainerCallback):
        def on_step_end(self, args, state, control, **kw):
            if state.global_step == 5:
                raise Stop

    cut = tmp_path / "cut"
    path = H.write_recipe(tmp_path / "cut.yaml", recipe(work, cut))
    with pytest.raises(Stop):
        llm.train(path, callbacks=[StopAt()])
    assert (cut / "stages" / "0-po" / "checkpoints" / "checkpoint-3" / "trainer_state.json").exists()
    llm.train(path)  # resumes from checkpoint-3: steps 4..6 run again

    a = json.loads((full / "stages" / "0-po" / "DONE").read_text())
    b = json.loads((cut / "stages" / "0-po" / "DONE").read_text())
    assert b["resumed_from_step"] == 3 and a["resumed_from_step"] is None
    assert a["global_step"] == b["global_step"] == 6
    assert a["reference_forward_passes"] == b["reference_forward_passes"] == 6  # one per micro-batch, whole stage
    assert b["train_loss"] == pytest.approx(a["train_loss"], abs=1e-6)
    fa, fb = _lines(full), _lines(cut)
    assert fb[-1]["train_loss"] == pytest.approx(fa[-1]["train_loss"], abs=1e-6)  # the closing metrics line
    assert fa[-1]["train_loss"] == pytest.approx(a["train_loss"], abs=1e-9)
    steps_a = [(m["step"], m["num_tokens"], m["loss"]) for m in fa if "loss" in m]
    steps_b = [(m["step"], m["num_tokens"], m["loss"]) for m in fb if "loss" in m]
    assert [s[:2] for s in steps_a] == [s[:2] for s in steps_b]  # num_tokens counts the whole stage too
    assert all(math.isclose(x[2], y[2], abs_tol=1e-5) for x, y in zip(steps_a, steps_b))
    ra = json.loads((full / "run.json").read_text())["stages_done"][0]
    rb = json.loads((cut / "run.json").read_text())["stages_done"][0]
    assert {k: v for k, v in ra.items() if k not in ("train_loss", "resumed_from_step")} == \
        {k: v for k, v in rb.items() if k not in ("train_loss", "resumed_from_step")}

    # a finished run returns at once, before torch / transformers / TRL are imported
    code = ("import sys; from mpo.cli import main; rc = main(['train', sys.argv[1]]); "
            "print(rc, sorted(m for m in ('torch', 'transformers', 'trl', 'peft', 'accelerate', 'datasets') "
            "if m in sys.modules))")
    env = {**os.environ, "PYTHONPATH": str(H.ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=120,
                         env=env, cwd=str(tmp_path))
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().splitlines()[-1] == "0 []"
