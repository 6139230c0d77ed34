"""The mpo command line: objectives listing, gradient plots of named and saved objectives, demo."""

import json
import subprocess
import sys

import pytest

import mpo
from mpo.cli import main

pytest.importorskip("matplotlib")


def test_objectives_lists_every_objective(capsys):
    assert main(["objectives"]) == 0
    out = capsys.readouterr().out
    for name in mpo.list_objectives():
        assert f"\n{name} " in "\n" + out
    for m in mpo.list_mirror_maps():
        assert m in out
    assert "beta=0.1" in out


def test_objectives_json(capsys):
    assert main(["objectives", "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in table["objectives"]] == mpo.list_objectives()
    dpo = next(r for r in table["objectives"] if r["name"] == "dpo")
    assert dpo["hyperparameters"]["beta"] == 0.1 and dpo["needs_reference"]


def _is_png(path):
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def test_plot_named_objective(tmp_path):
    out = tmp_path / "simpo.png"
    assert main(["plot-objective", "simpo", "beta=2.5", "gamma=0.5", "--out", str(out), "--points", "31"]) == 0
    assert _is_png(out)
    info = json.loads(out.with_suffix(".json").read_text())
    assert info["objective"] == {"name": "simpo", "params": {"beta": 2.5, "gamma": 0.5}}
    assert info["versions"]["numpy"]


def test_plot_saved_learned_objective(tmp_path):
    path = mpo.save_objective(mpo.learned_objective("orpo", lam=0.5), tmp_path / "found.json")
    out = tmp_path / "found.png"
    assert main(["plot-objective", str(path), "--out", str(out), "--points", "31", "--range", "-300", "-50", "--log"]) == 0
    assert _is_png(out)


def test_errors_exit_2_with_message(tmp_path, capsys):
    assert main(["plot-objective", "simpoo", "--out", str(tmp_path / "x.png")]) == 2
    assert "Did you mean 'simpo'" in capsys.readouterr().err
    assert main(["plot-objective", "dpo", "bta=1", "--out", str(tmp_path / "x.png")]) == 2
    assert not (tmp_path / "x.png").exists()


def test_demo_writes_its_outputs(tmp_path):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    assert _is_png(tmp_path / "gradient_landscapes.png")
    assert "| ta_mpo |" in (tmp_path / "objectives.md").read_text()
    assert json.loads((tmp_path / "run.json").read_text())["command"] == "demo"


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "mpo.cli", "objectives"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "ta_mpo" in r.stdout


def test_core_imports_without_frameworks():
    code = "import sys, mpo, mpo.cli; mpo.cli.build_parser(); bad = [m for m in ('torch', 'jax', 'transformers') if m in sys.modules]; print(bad)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr


FRONT_ENDS = ("bench_mujoco", "bench_llm", "llm", "eval")


def test_core_names_no_front_end():
    """Nothing in mpo/ imports a front end (they register through entry points)."""
    import ast
    from pathlib import Path

    root = Path(mpo.__file__).parent
    offenders = []
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            offenders += [f"{path.relative_to(root)}: {n}" for n in names if n.split(".")[0] in FRONT_ENDS]
        text = path.read_text()
        offenders += [f"{path.relative_to(root)}: names {m!r}" for m in [f"{f}." for f in FRONT_ENDS]
                      if f'"{m}' in text or f"'{m}" in text]
    assert offenders == []


def test_front_ends_register_through_entry_points():
    from mpo.cli import command_modules
    from mpo.recipe import kinds

    assert {"llm.cli", "eval.cli", "bench_mujoco.cli", "bench_llm.cli", "mpo.rl.cli"} <= set(command_modules())
    assert {"llm", "mujoco", "rl", "llm_bench", "ifeval_bench"} <= set(kinds())


def test_every_front_ends_messages_are_shown(capsys):
    """INFO from each front end's own logger reaches the user (bench_llm's did not), libraries' do not."""
    import logging

    from mpo.cli import own_loggers

    assert set(FRONT_ENDS) | {"mpo"} <= set(own_loggers())
    from mpo.cli import main

    main(["objectives"])  # sets the levels
    for name in FRONT_ENDS:
        assert logging.getLogger(f"{name}.anything").getEffectiveLevel() == logging.INFO, name
    assert logging.getLogger("transformers").getEffectiveLevel() >= logging.WARNING


@pytest.mark.parametrize("argv,message", [
    (["plot-objective", "dpo", "--points", "0"], "--points: expected an integer >= 1"),
    (["plot-objective", "dpo", "--progress", "1.5"], "--progress: expected a number in [0, 1]"),
    (["plot-objective", "dpo", "--length", "-1"], "--length: expected a number > 0"),
    (["plot-objective", "dpo", "--range", "nan", "1"], "--range: expected a finite number"),
    (["bench", "evaluate", "x", "--episodes", "0"], "--episodes: expected an integer >= 1"),
    (["bench", "experts", "--task", "ant", "--steps", "-5"], "--steps: expected a number > 0"),
])
def test_out_of_range_options_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_plot_range_must_be_increasing(capsys, tmp_path):
    assert main(["plot-objective", "dpo", "--range", "-8", "-14", "--out", str(tmp_path / "x.png")]) == 2
    assert "LO < HI" in capsys.readouterr().err


def test_core_has_no_import_cycle():
    """No module of mpo/ reaches itself through relative imports (module level or inside functions):
    general helpers live below the modules that use them (mpo.inputs, mpo.yaml_text, mpo.numerics)."""
    import ast
    from pathlib import Path

    root = Path(mpo.__file__).parent
    graph = {}
    for path in root.rglob("*.py"):
        parts = ("mpo", *path.relative_to(root).with_suffix("").parts)
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level >= 1:
                base = parts[: len(parts) - node.level]
                deps.add(".".join(base) + (f".{node.module}" if node.module else ""))
        graph[".".join(parts).removesuffix(".__init__")] = {d.removesuffix(".__init__") for d in deps}

    def reach(a, seen):
        for b in graph.get(a, ()):
            if b not in seen:
                seen.add(b)
                reach(b, seen)
        return seen

    assert sorted(a for a in graph if a in reach(a, set())) == []
