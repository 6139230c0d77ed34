"""eval.records: reading instruction sets and outputs, and the instruction-matching check."""

import json

import pytest

from eval.records import check_same_instructions, load_instructions, load_outputs, order_like
from mpo.errors import FileFormatError, InputError


def test_instruction_formats_agree(tmp_path):
    texts = ["name a colour", "tell me one", "say now"]
    (tmp_path / "a.json").write_text(json.dumps(texts))
    (tmp_path / "b.jsonl").write_text("\n".join(json.dumps({"instruction": t, "dataset": "d"}) for t in texts) + "\n")
    (tmp_path / "c.csv").write_text("instruction,dataset\n" + "\n".join(f'"{t}",d' for t in texts) + "\n")
    a, b, c = (load_instructions(tmp_path / f) for f in ("a.json", "b.jsonl", "c.csv"))
    assert [r["instruction"] for r in a] == [r["instruction"] for r in b] == [r["instruction"] for r in c] == texts
    assert b[0]["dataset"] == c[0]["dataset"] == "d" and "dataset" not in a[0]


def test_bad_rows_are_named(tmp_path):
    f = tmp_path / "o.json"
    f.write_text(json.dumps([{"instruction": "a", "output": "x"}, {"instruction": "b"}]))
    with pytest.raises(FileFormatError, match=r"o.json: row 1 has no 'output'"):
        load_outputs(f)
    f.write_text(json.dumps([{"instruction": "a", "output": "x"}, {"prompt": "b", "output": "y"}]))
    with pytest.raises(FileFormatError, match=r"row 1 has no 'instruction'"):
        load_outputs(f)
    f.write_text(json.dumps([{"instruction": "a", "output": "x"}, {"instruction": "a", "output": "y"}]))
    with pytest.raises(FileFormatError, match=r"duplicated instruction.*rows 0 and 1"):
        load_outputs(f)
    f.write_text(json.dumps([{"instruction": "a", "output": "x", "generator": "m1"},
                             {"instruction": "b", "output": "y", "generator": "m2"}]))
    with pytest.raises(FileFormatError, match="2 generators"):
        load_outputs(f)
    with pytest.raises(FileFormatError, match="unsupported file type"):
        load_outputs(tmp_path / "x.pkl")


def test_generator_filled_when_absent(tmp_path):
    f = tmp_path / "mine.json"
    f.write_text(json.dumps([{"instruction": "a", "output": "x"}]))
    assert load_outputs(f)[0]["generator"] == "mine"
    assert load_outputs(f, default_generator="m")[0]["generator"] == "m"


def test_mismatch_names_the_missing_instructions():
    ref = [{"instruction": s} for s in ("alpha question", "beta question", "gamma question")]
    model = [{"instruction": s} for s in ("alpha question", "gamma question", "delta question")]
    with pytest.raises(InputError) as e:
        check_same_instructions(model, ref, "m.json", "r.json")
    msg = str(e.value)
    assert "1 reference instruction(s) have no model output: 'beta question'" in msg
    assert "1 model instruction(s) are not in the reference: 'delta question'" in msg
    assert "m.json" in msg and "r.json" in msg
    check_same_instructions(list(reversed(ref)), ref, "m", "r")  # same set, other order: fine
    assert [r["instruction"] for r in order_like(list(reversed(ref)), [r["instruction"] for r in ref])] == \
        [r["instruction"] for r in ref]


def test_whitespace_only_mismatch_is_pointed_out():
    ref = [{"instruction": "name a colour"}]
    model = [{"instruction": "name a colour "}]
    with pytest.raises(InputError, match="differ only in whitespace"):
        check_same_instructions(model, ref, "m", "r")
