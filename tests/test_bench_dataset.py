"""Preference datasets: the Bradley-Terry judge, label noise, trajectory pools, the cache and file errors.

Tiny scale: two checkpoints (a copy of the shipped ``ant_original`` and a random network), pools of 6 rows
of trajectories of at most 30 steps on the native engine (well under a second each).
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from mpo.errors import FileFormatError

EXPERT = Path(__file__).resolve().parent.parent / "bench_mujoco" / "experts" / "ant_original"
ROWS, T, TEMP, SEED = 6, 30, 10.0, 0


def _sigmoid64(x):
    x = np.asarray(x, np.float64)
    return np.where(x >= 0, 1.0 / (1.0 + np.exp(-np.abs(x))), np.exp(-np.abs(x)) / (1.0 + np.exp(-np.abs(x))))


# -- fixtures ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def agents(tmp_path_factory):
    """(good, bad) checkpoint folders: a copy of the shipped original agent, and a random network."""
    from bench_mujoco.checkpoint import load_checkpoint, save_checkpoint
    from bench_mujoco.policy import init_params

    root = tmp_path_factory.mktemp("agents")
    good = root / "good"
    shutil.copytree(EXPERT, good)
    _, config, _ = load_checkpoint(good)
    bad = save_checkpoint(root / "bad", init_params(config, seed=3), config, {"label": "bad"})
    return good, bad


def _settings():
    from bench_mujoco.dataset import Setting

    return {"base": [Setting("base", "base"), Setting("noisy", "noisy", 0.3)], "mixed": [Setting("mixed", "mixed")]}


def _build(cache, agents, pool, settings=None, seed=SEED):
    from bench_mujoco import dataset as ds

    good, bad = agents
    return ds.build_pool(cache, "tla", good, bad, pool, ROWS, T, seed,
                         _settings()[pool] if settings is None else settings, TEMP, nthread=1)


@pytest.fixture(scope="module")
def pools(tmp_path_factory, agents):
    cache = tmp_path_factory.mktemp("cache")
    return {"cache": cache, "base": _build(cache, agents, "base"), "mixed": _build(cache, agents, "mixed")}


# -- the judge ---------------------------------------------------------------------------------------------


def test_zero_temperature_always_picks_the_higher_return():
    from bench_mujoco.dataset import bradley_terry

    rng = np.random.default_rng(0)
    returns = rng.normal(0.0, 1.0, (500, 2))
    returns[:5, 1] = returns[:5, 0] + 1e-9  # tiny differences still decide
    chosen, p_first = bradley_terry(returns, 0.0, np.random.default_rng(1))
    np.testing.assert_array_equal(chosen, np.where(returns[:, 0] > returns[:, 1], 0, 1))
    np.testing.assert_array_equal(p_first, (returns[:, 0] > returns[:, 1]).astype(np.float64))
    assert chosen.dtype == np.int8


def test_large_temperature_is_a_fair_coin():
    from bench_mujoco.dataset import bradley_terry

    n = 20000
    returns = np.random.default_rng(0).normal(0.0, 100.0, (n, 2))
    chosen, p_first = bradley_terry(returns, 1e9, np.random.default_rng(2))
    np.testing.assert_allclose(p_first, 0.5, atol=1e-6)
    assert abs((chosen == 0).mean() - 0.5) < 4 * np.sqrt(0.25 / n)
    # and the chosen one has the higher return only about half of the time
    higher = returns[np.arange(n), chosen] >= returns[np.arange(n), 1 - chosen]
    assert abs(higher.mean() - 0.5) < 4 * np.sqrt(0.25 / n)


@pytest.mark.parametrize("temperature", [0.5, 10.0, 250.0])
def test_p_first_is_the_sigmoid_of_the_scaled_return_difference(temperature):
    from bench_mujoco.dataset import bradley_terry

    rng = np.random.default_rng(3)
    returns = rng.normal(0.0, 30.0, (2000, 2))
    _, p_first = bradley_terry(returns, temperature, np.random.default_rng(0))
    expected = _sigmoid64((returns[:, 0] - returns[:, 1]) / temperature)
    assert p_first.dtype == np.float64
    np.testing.assert_allclose(p_first, expected, rtol=1e-9, atol=1e-14)


def test_labels_are_drawn_with_the_judges_probability():
    from bench_mujoco.dataset import bradley_terry

    n = 40000
    p = 0.8
    diff = 10.0 * np.log(p / (1 - p))  # sigmoid(diff / 10) = 0.8
    returns = np.stack([np.full(n, diff), np.zeros(n)], 1)
    chosen, p_first = bradley_terry(returns, 10.0, np.random.default_rng(5))
    np.testing.assert_allclose(p_first, p, rtol=1e-12)
    assert abs((chosen == 0).mean() - p) < 4 * np.sqrt(p * (1 - p) / n)


@pytest.mark.parametrize("temperature", [0.0, 1.0, 1e6])
def test_equal_returns_give_one_half(temperature):
    from bench_mujoco.dataset import bradley_terry

    n = 20000
    returns = np.full((n, 2), 12.5)
    chosen, p_first = bradley_terry(returns, temperature, np.random.default_rng(4))
    np.testing.assert_array_equal(p_first, 0.5)
    assert abs((chosen == 0).mean() - 0.5) < 4 * np.sqrt(0.25 / n)


# -- settings ------------------------------------------------------------------------------------------------


def _returns(n=4000, seed=0):
    return np.random.default_rng(seed).normal(0.0, 20.0, (n, 2))


def test_base_setting_has_no_flips():
    from bench_mujoco.dataset import Setting, label

    lab = label(_returns(), Setting("base", "base"), TEMP, seed=0)
    assert not lab["flipped"].any() and lab["flipped"].dtype == bool
    assert set(np.unique(lab["chosen"])) <= {0, 1}


def test_noisy_flips_a_fraction_of_the_base_labels():
    from bench_mujoco.dataset import Setting, label

    returns = _returns()
    n = returns.shape[0]
    base = label(returns, Setting("base", "base"), TEMP, seed=0)
    noisy = label(returns, Setting("noisy-0.3", "noisy", 0.3), TEMP, seed=0)
    frac = noisy["flipped"].mean()
    assert abs(frac - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n), frac
    # the same judge draws before the flips: unflipped rows keep the base label, flipped ones invert it
    np.testing.assert_array_equal(noisy["p_first"], base["p_first"])
    keep = ~noisy["flipped"]
    np.testing.assert_array_equal(noisy["chosen"][keep], base["chosen"][keep])
    np.testing.assert_array_equal(noisy["chosen"][~keep], 1 - base["chosen"][~keep])
    assert noisy["chosen"].dtype == np.int8
    # a noisy setting of another name but the same flip probability flips the same rows
    other = label(returns, Setting("other", "noisy", 0.3), TEMP, seed=0)
    np.testing.assert_array_equal(other["flipped"], noisy["flipped"])


def test_labels_are_a_function_of_the_seed():
    from bench_mujoco.dataset import Setting, label

    returns = _returns()
    for s in (Setting("base", "base"), Setting("noisy", "noisy", 0.3)):
        a, b, c = (label(returns, s, TEMP, seed=k) for k in (7, 7, 8))
        for key in ("chosen", "flipped", "p_first"):
            np.testing.assert_array_equal(a[key], b[key])
        assert (a["chosen"] != c["chosen"]).any()
        np.testing.assert_array_equal(a["p_first"], c["p_first"])  # the probabilities depend on returns only
    assert (label(returns, Setting("n", "noisy", 0.3), TEMP, 7)["flipped"]
            != label(returns, Setting("n", "noisy", 0.3), TEMP, 8)["flipped"]).any()


# -- pools -----------------------------------------------------------------------------------------------------


def test_pool_files_and_shapes(pools):
    from bench_mujoco.tasks import get_task

    task = get_task("tla")
    for pool in ("base", "mixed"):
        folder = pools[pool]
        assert folder.parent == pools["cache"] and folder.name.startswith(f"tla-{pool}-")
        assert (folder / "DONE").exists() and (folder / "dataset.json").exists()
        with np.load(folder / "pool.npz", allow_pickle=False) as z:
            got = {k: (z[k].shape, z[k].dtype) for k in z.files}
        nq, nv = task.mj_model().nq, task.mj_model().nv
        assert got == {"obs": ((ROWS, 2, T, 27), np.float32), "raw_action": ((ROWS, 2, T, 8), np.float32),
                       "length": ((ROWS, 2), np.int32), "returns": ((ROWS, 2), np.float64),
                       "agent": ((ROWS, 2), np.int8), "start_qpos": ((ROWS, nq), np.float64),
                       "start_qvel": ((ROWS, nv), np.float64)}
        doc = json.loads((folder / "dataset.json").read_text())
        assert doc["format"] == "mpo-bench-dataset/1" and doc["spec"]["rows"] == ROWS and doc["spec"]["pool"] == pool
        assert doc["agents"]["bad"]["label"] == "bad"
    names = sorted(p.name for p in pools["base"].iterdir())
    assert names == ["DONE", "dataset.json", "labels_base_T10.npz", "labels_noisy_T10.npz", "pool.npz"]


def test_base_pool_pairs_one_good_with_one_bad_and_mixed_pool_draws_agents(pools):
    from bench_mujoco import dataset as ds

    base = ds.read_pool(pools["base"])
    assert (np.sort(base["agent"], 1) == [ds.GOOD, ds.BAD]).all()
    mixed = ds.read_pool(pools["mixed"])
    assert set(np.unique(mixed["agent"])) <= {0, 1}
    # the mixed pool has its own start states
    assert not np.allclose(mixed["start_qpos"], base["start_qpos"])


def test_trajectories_end_with_zeros_and_share_the_start_state(pools):
    from bench_mujoco import dataset as ds
    from bench_mujoco.native import NativeEngine

    for pool in ("base", "mixed"):
        p = ds.read_pool(pools[pool])
        L = p["length"]
        assert ((L >= 1) & (L <= T)).all()
        dead = np.arange(T)[None, None, :] >= L[..., None]
        assert (p["obs"][dead] == 0).all() and (p["raw_action"][dead] == 0).all()
        live = ~dead
        assert (np.abs(p["obs"][live]).sum(-1) > 0).all()  # every step before the end was recorded
        # both slots of a row start from the row's start state
        np.testing.assert_array_equal(p["obs"][:, 0, 0], p["obs"][:, 1, 0])
        with NativeEngine("tla", nthread=1) as eng:
            first = eng.observe(eng.state_at(p["start_qpos"], p["start_qvel"]))
        np.testing.assert_allclose(p["obs"][:, 0, 0], first, rtol=1e-6, atol=1e-6)
    # the random agent falls over within 30 steps at least sometimes: the zero padding was exercised
    assert (ds.read_pool(pools["base"])["length"] < T).any()


def test_returns_are_the_tla_returns_of_the_stored_actions(pools):
    """Replaying each trajectory's actions from its start state gives its stored return and length."""
    from bench_mujoco import dataset as ds
    from bench_mujoco.native import NativeEngine

    p = ds.read_pool(pools["base"])
    n = 2 * ROWS
    raw = p["raw_action"].reshape(n, T, -1).astype(np.float64)
    L = p["length"].reshape(n)
    ret, ended = np.zeros(n), np.zeros(n, np.int64)
    with NativeEngine("tla", nthread=1) as eng:
        s = eng.state_at(np.repeat(p["start_qpos"], 2, 0), np.repeat(p["start_qvel"], 2, 0))
        for t in range(T):
            s, _, terms = eng.step(s, np.tanh(raw[:, t]))
            ret += np.where(t < L, terms["reward"], 0.0)
            ended = np.where((ended == 0) & (terms["done"] > 0.5), t + 1, ended)
    ended = np.where(ended == 0, T, ended)
    # The stored pre-tanh actions are float32, so the replay differs from the original by rounding, and
    # the Ant's dynamics are chaotic: a trajectory that grazes the termination height can end a step
    # earlier or later in the replay (one of these 12 does). The others replay to their stored length
    # and return.
    same = ended == L
    assert np.abs(ended - L).max() <= 1 and same.sum() >= n - 1, (ended, L)
    np.testing.assert_allclose(ret[same], p["returns"].reshape(n)[same], rtol=1e-4, atol=0.05)
    assert np.isfinite(p["returns"]).all()


def test_pool_is_a_function_of_the_seed(tmp_path, agents, pools):
    again = _build(tmp_path / "other", agents, "base")
    assert again.name == pools["base"].name  # the cache key is the spec, not the cache folder
    with (np.load(pools["base"] / "pool.npz", allow_pickle=False) as a,
          np.load(again / "pool.npz", allow_pickle=False) as b):
        assert a.files == b.files
        for k in a.files:
            assert a[k].tobytes() == b[k].tobytes(), k
    from bench_mujoco import dataset as ds

    for s in _settings()["base"]:
        a, b = ds.read_labels(pools["base"], s, TEMP), ds.read_labels(again, s, TEMP)
        assert all(a[k].tobytes() == b[k].tobytes() for k in a)
    other = _build(tmp_path / "seed1", agents, "base", seed=1)
    assert other.name != pools["base"].name
    assert not np.array_equal(ds.read_pool(other)["start_qpos"], ds.read_pool(again)["start_qpos"])


def test_a_finished_pool_is_read_from_the_cache(monkeypatch, agents, pools):
    from bench_mujoco import dataset as ds

    before = (pools["base"] / "pool.npz").stat().st_mtime_ns

    def boom(*a, **k):
        raise AssertionError("generate_pool called for a cached pool")

    monkeypatch.setattr(ds, "generate_pool", boom)
    assert _build(pools["cache"], agents, "base") == pools["base"]
    assert (pools["base"] / "pool.npz").stat().st_mtime_ns == before


def test_a_folder_without_done_is_rebuilt(tmp_path, monkeypatch, agents):
    from bench_mujoco import dataset as ds

    folder = _build(tmp_path, agents, "base")
    reference = ds.read_pool(folder)
    (folder / "DONE").unlink()
    (folder / "pool.npz").write_bytes(b"half-written")
    with pytest.raises(FileFormatError, match="no DONE"):
        ds.read_pool(folder)
    calls = []
    real = ds.generate_pool
    monkeypatch.setattr(ds, "generate_pool", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert _build(tmp_path, agents, "base") == folder
    assert calls == [1]
    assert (folder / "DONE").exists()
    rebuilt = ds.read_pool(folder)
    assert all(np.array_equal(rebuilt[k], reference[k]) for k in reference)
    assert not folder.with_name(folder.name + ".tmp").exists()


def test_changing_a_settings_flip_relabels_the_cached_pool(tmp_path, agents):
    """A setting keeps its name but gets another flip probability (or kind): its labels must follow."""
    from bench_mujoco import dataset as ds

    s3, s1 = ds.Setting("noisy", "noisy", 0.3), ds.Setting("noisy", "noisy", 0.1)
    folder = _build(tmp_path, agents, "base", [s3])
    returns = ds.read_pool(folder)["returns"]
    _build(tmp_path, agents, "base", [s1])
    got = ds.read_labels(folder, s1, TEMP)
    want = ds.label(returns, s1, TEMP, SEED)
    for k in ("chosen", "flipped", "p_first"):
        np.testing.assert_array_equal(got[k], want[k])
    doc = json.loads((folder / "dataset.json").read_text())
    assert doc["labels"][ds.labels_name(s1, TEMP)]["setting"]["flip"] == 0.1
    # and a setting of that name that became a base setting has no flips
    _build(tmp_path, agents, "base", [ds.Setting("noisy", "base")])
    assert not ds.read_labels(folder, ds.Setting("noisy", "base"), TEMP)["flipped"].any()


# -- file errors ---------------------------------------------------------------------------------------------------


def _copy(folder, tmp_path):
    dst = tmp_path / folder.name
    shutil.copytree(folder, dst)
    return dst


@pytest.mark.parametrize("damage", ["missing", "garbage", "truncated", "bad-crc"])
def test_a_damaged_pool_file_is_a_file_format_error(tmp_path, pools, damage):
    from bench_mujoco import dataset as ds

    folder = _copy(pools["base"], tmp_path)
    file = folder / "pool.npz"
    raw = file.read_bytes()
    if damage == "missing":
        file.unlink()
    elif damage == "garbage":
        file.write_bytes(b"not an npz file at all" * 10)
    elif damage == "truncated":
        file.write_bytes(raw[: len(raw) // 2])
    else:
        # flip the bits (zeros could land on zeros already there: the padding after a trajectory's end)
        file.write_bytes(raw[:2000] + bytes(b ^ 0xFF for b in raw[2000:2100]) + raw[2100:])
    with pytest.raises(FileFormatError) as e:
        ds.read_pool(folder)
    assert str(file) in str(e.value) and "delete" in str(e.value)


def test_non_finite_or_misshapen_pool_arrays_are_rejected(tmp_path, pools):
    from bench_mujoco import dataset as ds

    folder = _copy(pools["base"], tmp_path)
    data = ds.read_pool(folder)
    data["returns"] = data["returns"].copy()
    data["returns"][4, 1] = np.nan
    np.savez(folder / "pool.npz", **data)
    with pytest.raises(FileFormatError, match="returns has NaN or inf in row 4"):
        ds.read_pool(folder)
    data["returns"][4, 1] = 0.0
    data["length"] = data["length"][:3]
    np.savez(folder / "pool.npz", **data)
    with pytest.raises(FileFormatError, match="array length has shape"):
        ds.read_pool(folder)


def test_a_label_file_with_a_chosen_of_two_names_the_row(tmp_path, pools):
    from bench_mujoco import dataset as ds

    folder = _copy(pools["base"], tmp_path)
    s = ds.Setting("base", "base")
    lab = ds.read_labels(folder, s, TEMP)
    lab["chosen"] = lab["chosen"].copy()
    lab["chosen"][3] = 2
    file = folder / ds.labels_name(s, TEMP)
    np.savez(file, **lab)
    with pytest.raises(FileFormatError) as e:
        ds.read_labels(folder, s, TEMP)
    assert str(file) in str(e.value) and "row 3" in str(e.value) and "got 2" in str(e.value)
    file.write_bytes(file.read_bytes()[:100])
    with pytest.raises(FileFormatError, match="not a readable label file"):
        ds.read_labels(folder, s, TEMP)
    with pytest.raises(FileFormatError, match="not a readable label file"):
        ds.read_labels(folder, ds.Setting("absent", "base"), TEMP)


# -- training arrays --------------------------------------------------------------------------------------------------


def test_preference_arrays_put_the_chosen_trajectory_first(pools):
    from bench_mujoco import dataset as ds

    pool = ds.read_pool(pools["base"])
    lab = {"chosen": np.array([0, 1, 1, 0, 1, 0], np.int8)}
    arr = ds.preference_arrays(pool, lab)
    for i, c in enumerate(lab["chosen"]):
        np.testing.assert_array_equal(arr["obs_c"][i], pool["obs"][i, c])
        np.testing.assert_array_equal(arr["raw_c"][i], pool["raw_action"][i, c])
        np.testing.assert_array_equal(arr["obs_r"][i], pool["obs"][i, 1 - c])
        np.testing.assert_array_equal(arr["raw_r"][i], pool["raw_action"][i, 1 - c])
        assert arr["len_c"][i] == pool["length"][i, c] and arr["len_r"][i] == pool["length"][i, 1 - c]
    assert arr["obs_c"].shape == (ROWS, T, 27) and arr["raw_r"].shape == (ROWS, T, 8)
    # with the base labels at T=10 the chosen one has the higher return in most rows
    base = ds.read_labels(pools["base"], ds.Setting("base", "base"), TEMP)
    chosen_ret = pool["returns"][np.arange(ROWS), base["chosen"]]
    rejected_ret = pool["returns"][np.arange(ROWS), 1 - base["chosen"]]
    np.testing.assert_array_equal(ds.preference_arrays(pool, base)["len_c"],
                                  pool["length"][np.arange(ROWS), base["chosen"]])
    assert (chosen_ret >= rejected_ret).mean() >= 0.5
