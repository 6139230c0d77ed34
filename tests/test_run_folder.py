"""mpo.run_folder: the one run-folder lifecycle, atomic writes, DONE/FAILED; mpo.statistics: mean_se."""

import json

import numpy as np
import pytest

from mpo.errors import ConfigError
from mpo.run_folder import RunFolder, atomic_path, differing_keys, mark_done, mark_failed, read_done, write_json_atomic
from mpo.statistics import mean_se


def test_lifecycle_and_a_different_recipe_names_its_keys(tmp_path):
    folder = RunFolder(tmp_path / "run")
    text = "name: a\nnetwork:\n  kappa: 0.1\n  gamma: 0.9\nlist: [1, 2]\n"
    assert folder.start(text, kind="test", seed=3)
    assert json.loads(folder.file("run.json").read_text())["seed"] == 3
    assert folder.file("resolved_recipe.yaml").read_text() == text
    assert not folder.done
    folder.finish(cells=2)
    done = read_done(folder.path)
    assert done["status"] == "finished" and done["cells"] == 2
    assert not folder.start(text)  # finished: nothing to do
    with pytest.raises(ConfigError) as e:
        folder.start(text.replace("0.1", "0.2").replace("[1, 2]", "[1, 3]"))
    msg = str(e.value)
    assert "network.kappa: 0.1 -> 0.2" in msg and "list.1: 2 -> 3" in msg and "output_dir=" in msg


def test_failed_runs_never_look_finished(tmp_path):
    mark_done(tmp_path)
    mark_failed(tmp_path, "loss became NaN", stage="1-po", step=7)
    assert not (tmp_path / "DONE").exists()
    failed = json.loads((tmp_path / "FAILED").read_text())
    assert failed["reason"] == "loss became NaN" and failed["step"] == 7
    mark_done(tmp_path)
    assert not (tmp_path / "FAILED").exists() and read_done(tmp_path)["status"] == "finished"


def test_atomic_writes_leave_nothing_half_written(tmp_path):
    path = tmp_path / "x.json"
    write_json_atomic(path, {"a": 1})
    with pytest.raises(ValueError):
        write_json_atomic(path, {"a": float("nan")})  # refused: JSON has no NaN
    assert json.loads(path.read_text()) == {"a": 1}
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "y.bin") as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]


def test_mean_se_is_one_definition():
    x = np.array([1.0, 2.0, 4.0, 7.0])
    m, se = mean_se(x)
    assert m == pytest.approx(3.5) and se == pytest.approx(x.std(ddof=1) / 2)
    assert mean_se([5.0]) == (5.0, None)  # one value: no standard error (JSON null), never 0 or NaN
    assert mean_se(np.ones((2, 3)))[1] == 0.0
    with pytest.raises(ValueError):
        mean_se([])


def test_mean_se_along_an_axis_has_the_same_rule():
    """Arrays of means (seed-averaged curves): the same formula per position, NaN where n < 2 (a plot's
    band is absent, never a band of width 0), NaN values left out with omit_nan."""
    x = np.array([[1.0, 2.0, np.nan], [3.0, 6.0, 5.0], [5.0, 7.0, np.nan]])
    m, se = mean_se(x[:, :2], axis=0)
    for j in range(2):
        assert m[j] == mean_se(x[:, j])[0] and se[j] == mean_se(x[:, j])[1]  # bit for bit the scalar rule
    m, se = mean_se(x, axis=0, omit_nan=True)
    assert m[2] == 5.0 and np.isnan(se[2])  # one finite value in the last column
    assert se[0] == mean_se(x[:, 0])[1]
    m, se = mean_se(x[:1], axis=0)
    assert np.all(np.isnan(se))  # one seed: no standard error
    assert mean_se(x.T, axis=1, omit_nan=True)[0][2] == 5.0


def test_differing_keys_reports_added_and_removed():
    assert differing_keys({"a": 1, "b": {"c": 2}}, {"a": 1, "b": {"d": 2}}) == ["b.c: removed", "b.d: added"]
    assert differing_keys([1, 2], [1, 2, 3]) == ["recipe: [1, 2] -> [1, 2, 3]"]


def test_read_failed_is_the_one_reader_of_the_marker(tmp_path):
    from mpo.run_folder import FAILED, read_failed

    assert read_failed(tmp_path) is None
    mark_failed(tmp_path, "loss is NaN", stage="po", step=3)
    doc = read_failed(tmp_path)
    assert doc["reason"] == "loss is NaN" and doc["stage"] == "po" and doc["step"] == 3
    (tmp_path / FAILED).write_text("not json")
    assert read_failed(tmp_path) == {"reason": ""}  # still a failure


def test_replace_dir_moves_a_whole_folder_into_place(tmp_path):
    from mpo.run_folder import replace_dir, temporary_dir

    final = tmp_path / "out" / "pool"
    tmp = temporary_dir(final)
    tmp.mkdir(parents=True)
    (tmp / "a.txt").write_text("new")
    assert replace_dir(tmp, final) == final and (final / "a.txt").read_text() == "new" and not tmp.exists()
    tmp = temporary_dir(final)  # a second writer replaces it whole
    tmp.mkdir()
    (tmp / "b.txt").write_text("newer")
    replace_dir(tmp, final)
    assert sorted(p.name for p in final.iterdir()) == ["b.txt"]
    assert sorted(p.name for p in final.parent.iterdir()) == ["pool"]  # nothing left aside
    tmp = temporary_dir(final)  # keep_existing: another process finished first; theirs stays
    tmp.mkdir()
    (tmp / "c.txt").write_text("late")
    replace_dir(tmp, final, keep_existing=True)
    assert sorted(p.name for p in final.iterdir()) == ["b.txt"] and not tmp.exists()
