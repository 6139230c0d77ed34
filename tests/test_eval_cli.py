"""The `mpo eval` front end: registration, light imports, user errors exit 2 with a fix."""

import subprocess
import sys

from mpo.cli import build_parser, main

from test_eval_support import offline  # noqa: F401  (fixture)


def test_eval_registers_three_commands(capsys):
    parser = build_parser()
    for cmd in ("generate", "alpaca", "report"):
        try:
            parser.parse_args(["eval", cmd, "--help"])
        except SystemExit as e:
            assert e.code == 0
        assert f"usage: mpo eval {cmd}" in capsys.readouterr().out


def test_cli_import_stays_light():
    code = ("import sys, mpo.cli; mpo.cli.build_parser(); "
            "print(sorted(m for m in ('torch', 'transformers', 'alpaca_eval', 'pandas', 'peft', 'datasets') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_user_errors_exit_2(tmp_path, offline, capsys):
    assert main(["eval", "generate", "--model", "m", "--run", str(tmp_path)]) == 2
    assert "exactly one of --run RUN_DIR or --model" in capsys.readouterr().err
    assert main(["eval", "generate", "--model", "m", "--instructions", "x.json"]) == 2
    assert "--out DIR is required with --model" in capsys.readouterr().err
    assert main(["eval", "alpaca", str(tmp_path)]) == 2
    assert "no model outputs" in capsys.readouterr().err
    f = tmp_path / "o.json"
    f.write_text('[{"instruction": "a", "output": "b", "generator": "g"}]')
    assert main(["eval", "alpaca", str(f), "--reference", str(f), "--judge", "gpt5_judge"]) == 2
    assert "unknown judge" in capsys.readouterr().err
    assert main(["eval", "alpaca", str(f), "--reference", str(f), "--judge", "local_hf"]) == 2
    assert "both named 'g'; pass --name" in capsys.readouterr().err
