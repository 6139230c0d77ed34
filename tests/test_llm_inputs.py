"""Bad input to `mpo train` is refused before work starts: exit status 2, a message naming the file,
key or row and the fix, no traceback and no run folder. One test per class of bad input (mpo/inputs.py, llm/checks.py
and the row checks of llm/data.py)."""

from __future__ import annotations

import json

import pytest

import llm_helpers as H
from llm_helpers import one_torch_thread  # noqa: F401  (autouse fixture)
import tiny_lm

pytest.importorskip("torch")
pytest.importorskip("trl")

import llm  # noqa: E402
from mpo.inputs import check_range, child_path, path_name, read_text  # noqa: E402
from llm.data import check_rows  # noqa: E402
from mpo.cli import main  # noqa: E402
from mpo.errors import ConfigError, FileFormatError, InputError, MPOError  # noqa: E402


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("llm-inputs")
    return {"dir": d, "model": H.save_tiny_model(d / "tiny-llama"), "rows": tiny_lm.preference_rows(16, seed=0)}


def write_jsonl(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def recipe_file(work, tmp_path, data, name="r", **extra):
    r = H.tiny_recipe(work["model"], data, tmp_path / "run", {"name": "cpo"},
                      [{"name": "po", "max_steps": 2, "learning_rate": 1e-3}], **extra)
    return H.write_recipe(tmp_path / f"{name}.yaml", r)


def refused(work, tmp_path, data, error, match, **extra):
    """llm.train refuses with ``error`` matching ``match``; the CLI exits 2; nothing is written."""
    path = recipe_file(work, tmp_path, data, **extra)
    with pytest.raises(error, match=match):
        llm.train(path)
    assert not (tmp_path / "run").exists()
    return path


def bad_row(rows, i, **change):
    rows = [dict(r) for r in rows]
    rows[i].update(change)
    return rows


@pytest.mark.parametrize("change, match", [
    ({"chosen": ""}, r"row 3 \(line 4\): chosen is an empty string"),
    ({"rejected": None}, r"row 3 \(line 4\): rejected is missing \(null\)"),
    ({"chosen": 5}, r"row 3 \(line 4\): chosen is of type int"),
    ({"chosen": [{"role": "robot", "content": "x"}], "rejected": [{"role": "assistant", "content": "y"}],
      "prompt": [{"role": "user", "content": "q"}]}, r"row 3 \(line 4\): chosen message 0 has role 'robot'"),
    ({"chosen": [{"role": "assistant", "content": "x"}]}, r"row 3 \(line 4\): mixes plain strings and message lists"),
])
def test_bad_preference_rows_are_refused_naming_the_row(work, tmp_path, capsys, change, match):
    data = write_jsonl(tmp_path / "prefs.jsonl", bad_row(work["rows"], 3, **change))
    path = refused(work, tmp_path, data, InputError, match)
    assert main(["train", str(path)]) == 2
    err = capsys.readouterr().err
    assert "prefs.jsonl" in err and "Traceback" not in err and "fix or remove that row" in err


def test_malformed_jsonl_line_encoding_folder_and_missing_path(work, tmp_path):
    good = "".join(json.dumps(r) + "\n" for r in work["rows"])
    torn = tmp_path / "torn.jsonl"
    torn.write_text(good[:200] + "\n{not json\n" + good[200:])
    refused(work, tmp_path, torn, FileFormatError, r"torn.jsonl: line \d+ is not valid JSON")
    latin = tmp_path / "latin.jsonl"
    latin.write_bytes(good.replace("colour", "couleur é").encode("latin-1"))
    refused(work, tmp_path, latin, FileFormatError, r"latin.jsonl: not UTF-8 text .*save the file as UTF-8")
    folder = tmp_path / "folder.jsonl"
    folder.mkdir()
    refused(work, tmp_path, folder, InputError, r"folder.jsonl is a folder without data files")
    refused(work, tmp_path, tmp_path / "nowhere" / "prefs", InputError, r"no such data file or folder")


def test_identical_pairs_are_dropped_and_counted(work, tmp_path):
    rows = bad_row(bad_row(work["rows"], 2, rejected=work["rows"][2]["chosen"]), 7, rejected=work["rows"][7]["chosen"])
    assert check_rows([r["chosen"] for r in rows], [r["rejected"] for r in rows], None, "x") == [2, 7]
    from llm.data import build_data
    from llm.recipe import DataSpec, DatasetSpec

    data = write_jsonl(tmp_path / "same.jsonl", rows)
    stats = {}
    train, _ = build_data(DataSpec(train=[DatasetSpec(str(data))]), 0, stats)
    assert len(train) == 14 and all(r["chosen"] != r["rejected"] for r in train)
    (entry,) = stats["train"].values()
    assert entry["identical_dropped"] == 2 and entry["first_identical_rows"] == [2, 7] and entry["rows"] == 16
    everything = write_jsonl(tmp_path / "all-same.jsonl", [dict(r, rejected=r["chosen"]) for r in work["rows"]])
    refused(work, tmp_path, everything, InputError, "every row has identical chosen and rejected")


def test_model_path_remote_code_and_pickled_adapter(work, tmp_path):
    data = write_jsonl(tmp_path / "prefs.jsonl", work["rows"])
    refused(work, tmp_path, data, InputError, r"model.name_or_path: .*no-such-model: no such model folder",
            model={"name_or_path": str(tmp_path / "no-such-model")})
    remote = tmp_path / "remote"
    remote.mkdir()
    cfg = json.loads((work["model"] / "config.json").read_text())
    cfg.update(model_type="my_custom_lm", auto_map={"AutoModelForCausalLM": "modeling_x.MyLM"})
    (remote / "config.json").write_text(json.dumps(cfg))
    refused(work, tmp_path, data, ConfigError, r"needs code from the model repository.*model.trust_remote_code: true",
            model={"name_or_path": str(remote)})
    pickled = tmp_path / "adapter"
    pickled.mkdir()
    (pickled / "adapter_config.json").write_text("{}")
    (pickled / "adapter_model.bin").write_bytes(b"\x80\x04N.")  # a pickle: never opened
    with pytest.raises(FileFormatError, match=r"only as a pickle \(adapter_model.bin\).*safetensors") as e:
        llm.train(recipe_file(work, tmp_path, data, model={"adapter": str(pickled)}))
    assert "weights_only" not in str(e.value)
    bin_model = tmp_path / "bin-model"
    bin_model.mkdir()
    (bin_model / "config.json").write_text((work["model"] / "config.json").read_text())
    (bin_model / "pytorch_model.bin").write_bytes(b"\x80\x04N.")
    refused(work, tmp_path, data, FileFormatError, r"weights only as pickles \(pytorch_model.bin\)",
            model={"name_or_path": str(bin_model)})


@pytest.mark.parametrize("targets, match", [
    (["q_projj", "v_proj"], r"peft.target_modules: 'q_projj' matches no module of the model; its linear layers are "
                            r".*q_proj.*v_proj"),  # a typo beside a real name: PEFT would train without it
    (["attn"], r"'attn' matches no module"),  # none at all: PEFT's own traceback before
    (r".*\.nothing", r"matches no module"),  # a regular expression
])
def test_lora_targets_that_match_no_module_are_refused(work, tmp_path, targets, match):
    data = write_jsonl(tmp_path / "prefs.jsonl", work["rows"])
    refused(work, tmp_path, data, ConfigError, match, peft={"target_modules": targets})


def test_lora_target_matching_follows_peft():
    from llm.checks import unmatched_target_modules

    names = ["model.layers.0.self_attn.q_proj", "model.layers.0.mlp.up_proj", "lm_head"]
    assert unmatched_target_modules(names, ["q_proj", "up_proj", "lm_head"]) == []
    assert unmatched_target_modules(names, ["proj", "q_proj"]) == ["proj"]  # a suffix after a dot only
    assert unmatched_target_modules(names, r".*\.(q|v)_proj") == []
    assert unmatched_target_modules(names, "all-linear") == []


def test_chat_template_file_must_be_readable(work, tmp_path):
    data = write_jsonl(tmp_path / "prefs.jsonl", work["rows"])
    (tmp_path / "t.jinja").mkdir()
    refused(work, tmp_path, data, InputError, r"tokenizer.chat_template: .*t.jinja is a folder",
            tokenizer={"chat_template": str(tmp_path / "t.jinja")})


def test_names_that_become_paths():
    for bad in ("../x", "a/b", "..", ".hidden", "", "a\\b", " x"):
        with pytest.raises(ConfigError):
            path_name(bad, "name")
    assert path_name("gemma-7b_dpo+1.5", "name") == "gemma-7b_dpo+1.5"
    with pytest.raises(ConfigError, match="single plain name"):
        child_path("/tmp/out", "../../etc", "judge name")


def test_read_text_and_ranges(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_text(tmp_path / "none.txt", "--x")
    with pytest.raises(InputError, match="is a folder"):
        read_text(tmp_path, "--x")
    (tmp_path / "l1.txt").write_bytes("caf\xe9".encode("latin-1"))
    with pytest.raises(FileFormatError, match="not UTF-8"):
        read_text(tmp_path / "l1.txt", "--x")
    for v in (-1, float("nan"), float("inf"), True, "1"):
        with pytest.raises(ConfigError):
            check_range(v, "--t", low=0, low_open=True, allow_none=False)
    assert check_range(0.5, "--t", low=0, high=1) == 0.5
    assert issubclass(InputError, MPOError)
