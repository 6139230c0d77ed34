"""``mpo bench RECIPE`` end to end at toy scale: datasets, 12 cells, evaluation, table, plot, resume.

One run of a tiny recipe (TLA; agents: a copy of the shipped original agent and a random network; 8 rows
of 40 steps; base, noisy 0.3 and mixed; SFT, DPO (1 SFT epoch + 1), ORPO, TA-MPO; 2 agents per cell;
2 evaluation episodes of 40 steps) through the command line, shared by the tests of this module. JAX's
persistent compilation cache (in a temporary folder, for this module only) lets cells that compile the
same program reuse it.
"""

import contextlib
import csv
import io
import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from bench_mujoco.cli import expand_argv as _bench_shorthand
from conftest import benchmark_script
from mpo.cli import main

EXPERT = Path(__file__).resolve().parent.parent / "bench_mujoco" / "experts" / "ant_original"
SETTINGS = ["base", "noisy", "mixed"]
OBJECTIVES = ["SFT", "DPO", "ORPO", "TA-MPO"]
AGENTS, EPISODES = 2, 2


pytestmark = pytest.mark.usefixtures("jax_compilation_cache")  # tests/conftest.py


def _recipe(root: Path) -> dict:
    return {
        "kind": "mujoco",
        "name": "tiny",
        "description": "test bench",
        "task": "tla",
        "agents": {"good": str(root / "good"), "bad": str(root / "bad")},
        "dataset": {"rows": 8, "trajectory_length": 40, "cache_dir": str(root / "cache")},
        "settings": [{"name": "base", "kind": "base"}, {"name": "noisy", "kind": "noisy", "flip": 0.3},
                     {"name": "mixed", "kind": "mixed"}],
        "objectives": [{"label": "SFT", "name": "sft"},
                       {"label": "DPO", "name": "dpo", "params": {"beta": 0.1}},
                       {"label": "ORPO", "name": "orpo", "params": {"lam": 0.1, "squash_density": True}},
                       {"label": "TA-MPO", "name": "ta_mpo", "params": {"beta": 0.1, "schedule": "quadratic"}}],
        "training": {"epochs": 2, "sft_epochs": 1, "agents": AGENTS},
        "evaluation": {"episodes": EPISODES, "episode_length": 40},
        "output_dir": str(root / "run"),
        "nthread": 1,
        "seed": 2,
    }


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    from bench_mujoco.checkpoint import load_checkpoint, save_checkpoint
    from bench_mujoco.policy import init_params

    root = tmp_path_factory.mktemp("bench")
    shutil.copytree(EXPERT, root / "good")
    _, config, _ = load_checkpoint(root / "good")
    save_checkpoint(root / "bad", init_params(config, seed=3), config, {"label": "bad"})
    path = root / "tiny.yaml"
    path.write_text(yaml.safe_dump(_recipe(root), sort_keys=False))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["bench", str(path)])  # the shorthand of `mpo bench run RECIPE`
    return SimpleNamespace(root=root, path=path, run=root / "run", rc=rc, stdout=out.getvalue(), stderr=err.getvalue(),
                           config=config)


def _cells(run: Path):
    return [run / "cells" / s / o for s in SETTINGS for o in OBJECTIVES]


def test_the_run_writes_every_file(bench):
    assert bench.rc == 0, bench.stderr[-3000:]
    run = bench.run
    for name in ("resolved_recipe.yaml", "run.json", "datasets.json", "agents.json", "results.json", "results.csv",
                 "table.md", "table.csv", "plot.png", "DONE"):
        assert (run / name).is_file(), name
    assert (run / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    info = json.loads((run / "run.json").read_text())
    assert info["seed"] == 2 and info["kind"] == "bench-run" and info["recipe"] == str(bench.path)
    assert {"python", "numpy", "jax", "mujoco"} <= set(info["versions"])
    assert "run folder: " + str(run) in bench.stdout and "| objective | base | noisy | mixed |" in bench.stdout
    resolved = yaml.safe_load((run / "resolved_recipe.yaml").read_text())
    plans = {o["label"]: o["stages"] for o in resolved["objectives"]}
    assert plans == {"SFT": [{"objective": "self", "epochs": 2, "learning_rate": 0.001}],
                     "DPO": [{"objective": "sft", "epochs": 1, "learning_rate": 0.001}, {"objective": "self", "epochs": 1, "learning_rate": 0.001}],
                     "ORPO": [{"objective": "self", "epochs": 2, "learning_rate": 0.001}], "TA-MPO": [{"objective": "self", "epochs": 2, "learning_rate": 0.001}]}


def test_datasets_and_dataset_agents(bench):
    from bench_mujoco import dataset as ds

    d = json.loads((bench.run / "datasets.json").read_text())
    assert list(d) == SETTINGS
    assert d["base"]["folder"] == d["noisy"]["folder"] != d["mixed"]["folder"]  # noise changes labels only
    assert d["base"]["flipped"] == 0.0 and d["base"]["pairs"] == {"good-good": 0, "good-bad": 8, "bad-bad": 0}
    assert sum(d["mixed"]["pairs"].values()) == 8
    for s in SETTINGS:
        folder = Path(d[s]["folder"])
        assert folder.parent == bench.root / "cache" and (folder / d[s]["labels"]).is_file()
        setting = ds.Setting(s, *{"base": ("base", 0.0), "noisy": ("noisy", 0.3), "mixed": ("mixed", 0.0)}[s])
        lab = ds.read_labels(folder, setting, 10.0)
        assert d[s]["flipped"] == pytest.approx(lab["flipped"].mean())
        # the labels are the judge's on the pool's returns with the recipe's seed
        want = ds.label(ds.read_pool(folder)["returns"], setting, 10.0, 2)
        np.testing.assert_array_equal(lab["chosen"], want["chosen"])
    agents = json.loads((bench.run / "agents.json").read_text())
    assert set(agents) == {"good", "bad"} and agents["bad"]["label"] == "bad"
    for a in agents.values():
        assert a["episodes"] == EPISODES and math.isfinite(a["mean"]) and 1 <= a["mean_length"] <= 40


def test_results_cells_and_tables(bench):
    from safetensors.numpy import load_file

    res = json.loads((bench.run / "results.json").read_text())
    assert res["settings"] == SETTINGS and res["objectives"] == OBJECTIVES and res["task"] == "tla"
    assert [(c["setting"], c["objective"]) for c in res["cells"]] == [(s, o) for s in SETTINGS for o in OBJECTIVES]
    for c in res["cells"]:
        r = np.asarray(c["returns"])
        assert r.shape == (AGENTS, EPISODES) and np.asarray(c["lengths"]).shape == (AGENTS, EPISODES)
        np.testing.assert_allclose(c["per_agent"], r.mean(1))
        assert c["mean"] == pytest.approx(r.mean(1).mean())
        assert c["se"] == pytest.approx(r.mean(1).std(ddof=1) / math.sqrt(AGENTS))
        assert c["n_agents"] == AGENTS and c["episodes"] == EPISODES
    dpo = next(c for c in res["cells"] if c["objective"] == "DPO")
    assert [s["objective"]["name"] for s in dpo["stages"]] == ["sft", "dpo"]
    bad = load_file(str(bench.root / "bad" / "policy.safetensors"))
    for cdir in _cells(bench.run):
        for name in ("params.safetensors", "metrics.json", "returns.json", "DONE"):
            assert (cdir / name).is_file(), cdir / name
        params = load_file(str(cdir / "params.safetensors"))
        assert set(params) == set(bad) and all(v.shape == (AGENTS, *bad[k].shape) for k, v in params.items())
        np.testing.assert_array_equal(params["normalizer/std"][1], bad["normalizer/std"])  # init: the bad agent
        assert np.abs(params["policy/hidden_4/kernel"][0] - bad["policy/hidden_4/kernel"]).max() > 0  # trained
        m = json.loads((cdir / "metrics.json").read_text())
        assert m["agents"] == AGENTS
        assert [len(s["per_epoch"]) for s in m["stages"]] == ([1, 1] if cdir.name == "DPO" else [2])
        assert all(len(e["loss"]) == AGENTS for s in m["stages"] for e in s["per_epoch"])

    table = (bench.run / "table.md").read_text().splitlines()
    rows = [line for line in table if line.startswith("| ")]
    assert rows[0] == "| objective | base | noisy | mixed |"
    body = [r for r in rows[1:] if not r.startswith("| ---")]
    assert [r.split(" | ")[0][2:] for r in body] == [*OBJECTIVES, "*target agent (good, dataset)*",
                                                     "*original agent (bad, dataset)*"]
    for r in body:
        cols = [c.strip() for c in r.strip("|").split("|")]
        assert len(cols) == 1 + len(SETTINGS) and all(cols), r
    assert any("**" in r for r in body[:4])  # each column marks its best
    with open(bench.run / "table.csv") as f:
        t = list(csv.DictReader(f))
    assert len(t) == len(SETTINGS) * len(OBJECTIVES)
    with open(bench.run / "results.csv") as f:
        per_agent = list(csv.DictReader(f))
    assert len(per_agent) == len(SETTINGS) * len(OBJECTIVES) * AGENTS


def test_resume_trains_only_unfinished_cells(bench, monkeypatch):
    from bench_mujoco import offline

    cell = bench.run / "cells" / "noisy" / "ORPO"
    before = json.loads((cell / "returns.json").read_text())
    results_before = json.loads((bench.run / "results.json").read_text())["cells"]
    (cell / "DONE").unlink()
    (bench.run / "DONE").unlink()
    calls = []
    real = offline.train_agents

    def counting(*a, **k):
        calls.append(k.get("where"))
        return real(*a, **k)

    monkeypatch.setattr(offline, "train_agents", counting)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["bench", str(bench.path)]) == 0
    assert len(calls) == 1 and calls[0].endswith("cell noisy / ORPO")
    assert (cell / "DONE").exists() and (bench.run / "DONE").exists()
    after = json.loads((cell / "returns.json").read_text())
    np.testing.assert_allclose(after["returns"], before["returns"], rtol=1e-6)  # same seed, same result
    cells = json.loads((bench.run / "results.json").read_text())["cells"]
    assert [(c["setting"], c["objective"]) for c in cells] == [(c["setting"], c["objective"]) for c in results_before]
    assert [c["mean"] for c in cells] == pytest.approx([c["mean"] for c in results_before], rel=1e-6)
    # a finished run is not run again
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["bench", str(bench.path)]) == 0
    assert len(calls) == 1


def test_a_diverged_cell_is_recorded_and_the_others_go_on(bench, monkeypatch):
    """A cell whose training is not finite (LPO's unbounded margin does this on trajectory pairs) is a
    result, as in bench_llm: FAILED with the reason, "diverged" in the table and its reason below it,
    results.json's ``diverged``; the run finishes, and a rerun reads the failure back instead of training."""
    from bench_mujoco import offline

    real = offline.train_agents
    calls = []

    def diverging(*a, **k):
        calls.append(k["where"])
        if k["where"].endswith("cell noisy / DPO"):
            raise offline.NonFiniteLoss(f"{k['where']}: stage 1 (dpo), epoch 0, agent 1, step 2: the loss or its "
                                        "gradient is not finite (loss nan)")
        return real(*a, **k)

    monkeypatch.setattr(offline, "train_agents", diverging)
    out = bench.root / "diverged"
    args = ["bench", str(bench.path), f"output_dir={out}", "objectives=[{label: SFT, name: sft}, "
            "{label: DPO, name: dpo, params: {beta: 0.1}}]", "settings=[{name: base, kind: base}, "
            "{name: noisy, kind: noisy, flip: 0.3}]"]
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(args) == 0
    assert (out / "DONE").exists() and not (out / "cells" / "noisy" / "DPO" / "DONE").exists()
    failed = json.loads((out / "cells" / "noisy" / "DPO" / "FAILED").read_text())
    assert "agent 1, step 2" in failed["reason"]
    results = json.loads((out / "results.json").read_text())
    assert [(c["setting"], c["objective"]) for c in results["cells"]] == [("base", "SFT"), ("base", "DPO"),
                                                                          ("noisy", "SFT")]
    assert results["diverged"] == [{"setting": "noisy", "objective": "DPO", "cell": "cells/noisy/DPO",
                                    "reason": failed["reason"]}]
    table = (out / "table.md").read_text()
    assert "| DPO | " in table and " | diverged |" in table
    assert "Diverged cells (not in the table):\n- DPO, noisy: " in table and "(cells/noisy/DPO)" in table
    assert (out / "plot.png").is_file()
    n = len(calls)
    (out / "DONE").unlink()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(args) == 0
    assert len(calls) == n  # nothing trained again: the finished cells and the failure are read back
    assert json.loads((out / "results.json").read_text())["diverged"] == results["diverged"]


def test_dpo_starts_from_the_sft_cells_first_epochs_exactly(bench):
    """DPO's SFT epoch is the SFT cell's first epoch (same start, seed, data): it is not trained twice,
    and retraining the DPO cell alone (the SFT cell read back, so nothing to share) gives the same agents."""
    from safetensors.numpy import load_file

    cell = bench.run / "cells" / "base" / "DPO"
    metrics = json.loads((cell / "metrics.json").read_text())
    assert metrics["stages"][0]["shared_with"] == "SFT" and metrics["stages"][0]["epochs"] == 1
    assert [s["stage"] for s in metrics["stages"]] == ["0-sft", "1-dpo"]
    before = load_file(str(cell / "params.safetensors"))
    returns = json.loads((cell / "returns.json").read_text())["returns"]
    (cell / "DONE").unlink()
    (bench.run / "DONE").unlink()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["bench", str(bench.path)]) == 0
    alone = json.loads((cell / "metrics.json").read_text())
    assert "shared_with" not in alone["stages"][0]
    after = load_file(str(cell / "params.safetensors"))
    for k in before:
        np.testing.assert_array_equal(after[k], before[k], err_msg=k)
    assert json.loads((cell / "returns.json").read_text())["returns"] == returns


def test_a_different_recipe_into_the_same_folder_is_refused(bench, capsys):
    before = (bench.run / "resolved_recipe.yaml").read_text()
    assert main(["bench", str(bench.path), "training.learning_rate=0.01"]) == 2
    err = capsys.readouterr().err
    assert str(bench.run) in err and "different recipe" in err and "learning_rate" in err
    assert (bench.run / "resolved_recipe.yaml").read_text() == before


def test_dry_run_prints_the_resolved_recipe(bench, capsys):
    assert main(["bench", "run", str(bench.path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert out == (bench.run / "resolved_recipe.yaml").read_text()
    doc = yaml.safe_load(out)
    assert doc["objectives"][1]["stages"] == \
        [{"objective": "sft", "epochs": 1, "learning_rate": 0.001}, {"objective": "self", "epochs": 1, "learning_rate": 0.001}]
    assert doc["output_dir"] == str(bench.run) and doc["training"]["learning_rate"] == 1e-3
    # overrides show in a dry run, and nothing is refused or written
    assert main(["bench", "run", str(bench.path), "training.agents=3", "--dry-run"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["training"]["agents"] == 3


def test_dataset_subcommand_prints_the_pool_folders(bench, capsys):
    d = json.loads((bench.run / "datasets.json").read_text())
    assert main(["bench", "dataset", str(bench.path)]) == 0
    out = capsys.readouterr().out
    assert f"base: {d['base']['folder']}" in out and f"mixed: {d['mixed']['folder']}" in out
    assert "labels_noisy_T10.npz: chosen has the higher return" in out


def test_bench_shorthand():
    assert _bench_shorthand(["bench", "r.yaml", "a=1"]) == ["bench", "run", "r.yaml", "a=1"]
    assert _bench_shorthand(["-v", "bench", "r.yaml"]) == ["-v", "bench", "run", "r.yaml"]
    for sub in ("run", "dataset", "experts", "evaluate", "tasks"):
        assert _bench_shorthand(["bench", sub, "x"]) == ["bench", sub, "x"]
    assert _bench_shorthand(["bench"]) == ["bench"]
    assert _bench_shorthand(["validate", "r.yaml"]) == ["validate", "r.yaml"]


def test_best_marks_bold_the_best_and_those_that_overlap_it():
    from bench_mujoco.report import best_marks

    cells = {("A", "s"): {"mean": 100.0, "se": 5.0}, ("B", "s"): {"mean": 97.0, "se": 1.0},  # 98 >= 95: overlaps
             ("C", "s"): {"mean": 50.0, "se": 10.0},  # 60 < 95: clearly worse
             ("D", "s"): {"mean": 94.0, "se": None},  # no interval: 94 < 95
             ("A", "t"): {"mean": 1.0, "se": None}, ("C", "t"): {"mean": 2.0, "se": None}}
    marks = best_marks(cells, ["s", "t", "u"], ["A", "B", "C", "D"])
    assert marks == {("A", "s"), ("B", "s"), ("C", "t")}
    cells[("D", "s")]["se"] = 1.0  # 95 >= 95 now touches the best's interval
    assert ("D", "s") in best_marks(cells, ["s"], ["A", "B", "C", "D"])


def test_runs_at_other_seeds_pool_into_one_table(bench, tmp_path, capsys):
    """benchmarks/bench_pool_seeds.py: the tiny bench again at seed 3, pooled with the module's run: every
    cell's agents together (2 + 2), a verdict on the pooled cells; the same seed twice, a run that is not
    finished and a recipe that differs in more than its seed are refused (exit 2, the run named)."""
    module = benchmark_script("bench_pool_seeds")
    other = bench.root / "seed3"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["bench", str(bench.path), "seed=3", f"output_dir={other}"]) == 0
    capsys.readouterr()
    assert module.main([str(bench.run), str(other), "--discovered", "ORPO", "--setting", "noisy",
                        "--out", str(tmp_path / "pooled.md")]) == 0
    text = (tmp_path / "pooled.md").read_text()
    assert "over 4 agents" in text and "Pooled seeds: 2, 3" in text and "On noisy: ORPO " in text
    assert text.index("On noisy: ORPO ") < text.index("On mixed: ORPO ")  # the setting searched, then the others
    a = json.loads((bench.run / "results.json").read_text())["cells"]
    b = json.loads((other / "results.json").read_text())["cells"]
    x, y = (next(c for c in cs if (c["setting"], c["objective"]) == ("mixed", "DPO")) for cs in (a, b))
    mean = float(np.mean(x["per_agent"] + y["per_agent"]))
    assert f"{mean:.0f} ± " in text.split("| DPO |")[1].splitlines()[0]
    for runs, message in (([bench.run, bench.run], "seed 2 is already pooled"),):
        with pytest.raises(SystemExit) as e:
            module.main(list(map(str, runs)))
        assert e.value.code == 2 and message in capsys.readouterr().err
    changed = tmp_path / "changed"
    shutil.copytree(other, changed)
    recipe = yaml.safe_load((changed / "resolved_recipe.yaml").read_text())
    recipe["training"]["epochs"] += 1
    (changed / "resolved_recipe.yaml").write_text(yaml.safe_dump(recipe, sort_keys=False))
    with pytest.raises(SystemExit) as e:
        module.main([str(bench.run), str(changed)])
    assert e.value.code == 2 and f"{changed}: its recipe differs" in capsys.readouterr().err
    (changed / "DONE").unlink()
    with pytest.raises(SystemExit) as e:
        module.main([str(bench.run), str(changed)])
    assert e.value.code == 2 and f"{changed}: not a finished" in capsys.readouterr().err
