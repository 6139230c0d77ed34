"""mpo.es: the one evolution-strategy driver (evosax underneath)."""

import json

import numpy as np
import pytest

from mpo.errors import ConfigError
from mpo.es import StrategySpec, member_keys, search

jax = pytest.importorskip("jax")
TARGET = np.array([0.5, -0.3, 0.2, 0.1], np.float32)


def quadratic(population, keys, generation=0):
    return -np.sum((np.asarray(population) - TARGET) ** 2, axis=1)


@pytest.mark.parametrize("spec", [StrategySpec("open_es", 16, 0.05, 0.999, 0.05), StrategySpec("snes", 16, 0.3),
                                  StrategySpec("sep_cma_es", 16, 0.3),
                                  StrategySpec("open_es", 16, 0.05, 0.999, 0.05, shaping="pair_rank")],
                         ids=lambda s: f"{s.name}-{s.shaping}")
def test_strategies_find_the_optimum_of_a_quadratic(spec):
    res = search(quadratic, np.zeros(4), spec, generations=150, seed=0, show_progress=False)
    assert np.abs(res.mean - TARGET).max() < 0.05
    assert len(res.generations) == 150 and res.generations[-1]["best"] > res.generations[0]["best"]


def test_antithetic_pairs_share_their_keys():
    spec = StrategySpec(population=8)
    keys = jax.random.key_data(member_keys(jax.random.key(0), spec))
    np.testing.assert_array_equal(keys[:4], keys[4:])
    assert len({tuple(np.asarray(k).tolist()) for k in keys[:4]}) == 4


def test_diverged_members_rank_last_and_the_search_goes_on():
    calls = []

    def fitness(population, keys, generation):
        f = quadratic(population, keys, generation)
        f[0] = np.nan  # one member diverges every generation
        calls.append(f)
        return f

    res = search(fitness, np.zeros(4), StrategySpec("open_es", 16, 0.05, 0.999, 0.05), 100, show_progress=False)
    assert all(g["non_finite"] == 1 for g in res.generations)
    assert np.abs(res.mean - TARGET).max() < 0.1


def test_resume_ends_where_an_uninterrupted_search_ends(tmp_path):
    spec = StrategySpec("open_es", 8, 0.05, 0.99, 0.05)
    full = search(quadratic, np.zeros(4), spec, 12, seed=3, folder=tmp_path / "full", show_progress=False)
    search(quadratic, np.zeros(4), spec, 5, seed=3, folder=tmp_path / "cut", show_progress=False)  # "killed" at 5
    resumed = search(quadratic, np.zeros(4), spec, 12, seed=3, folder=tmp_path / "cut", show_progress=False)
    np.testing.assert_array_equal(full.mean, resumed.mean)
    lines = (tmp_path / "cut" / "generations.jsonl").read_text().splitlines()
    assert [json.loads(x)["generation"] for x in lines] == list(range(12))
    assert [g["best"] for g in resumed.generations] == [g["best"] for g in full.generations]
    with np.load(tmp_path / "cut" / "es_state.npz", allow_pickle=False) as z:  # plain arrays, no pickle
        assert int(z["generation"]) == 12


def test_pair_rank_is_the_sign_within_each_antithetic_pair():
    from mpo.es import pair_rank_shaping

    f = jax.numpy.asarray([3.0, -1.0, 2.0, 5.0, 1.0, 2.0])  # pairs (0, 3), (1, 4), (2, 5); evosax minimises
    np.testing.assert_array_equal(np.asarray(pair_rank_shaping(None, f, None, None)), [0, 0, 0.5, 1, 1, 0.5])
    # a pair's contribution does not depend on its task's scale: scaling one pair changes nothing
    g = f.at[jax.numpy.array([0, 3])].multiply(100.0)
    np.testing.assert_array_equal(np.asarray(pair_rank_shaping(None, g, None, None)),
                                  np.asarray(pair_rank_shaping(None, f, None, None)))


def test_bad_specs():
    with pytest.raises(ConfigError, match="pair_rank"):
        StrategySpec("snes", 16, shaping="pair_rank")
    with pytest.raises(ConfigError, match="even number"):
        StrategySpec(population=7)
    with pytest.raises(ConfigError, match="expected one of"):
        StrategySpec(name="cma")


def test_fitness_gets_the_generation_and_a_resume_says_where_it_starts(tmp_path, caplog):
    spec = StrategySpec("open_es", 8, 0.05, 0.99, 0.05)
    seen = []

    def fitness(population, keys, generation):
        seen.append(generation)
        return quadratic(population, keys)

    search(fitness, np.zeros(4), spec, 3, seed=3, folder=tmp_path, show_progress=False)
    with caplog.at_level("INFO", logger="mpo.es"):
        search(fitness, np.zeros(4), spec, 5, seed=3, folder=tmp_path, show_progress=False)
    assert seen == [0, 1, 2, 3, 4]  # the resumed search passes the checkpoint's next generation
    assert "resuming at generation 3 of 5" in caplog.text
    caplog.clear()
    with caplog.at_level("INFO", logger="mpo.es"):
        search(fitness, np.zeros(4), spec, 5, seed=3, folder=tmp_path, show_progress=False)
    assert seen == [0, 1, 2, 3, 4] and "all 5 generations are done" in caplog.text


@pytest.mark.parametrize("damage", ["truncate", "not_a_zip", "empty"])
def test_a_damaged_checkpoint_stops_the_search_naming_the_file_and_the_fix(tmp_path, damage):
    from mpo.errors import FileFormatError

    spec = StrategySpec("open_es", 8, 0.05, 0.99, 0.05)
    search(quadratic, np.zeros(4), spec, 2, seed=3, folder=tmp_path, show_progress=False)
    ckpt = tmp_path / "es_state.npz"
    data = ckpt.read_bytes()
    ckpt.write_bytes({"truncate": data[: len(data) // 2], "not_a_zip": b"this is not a checkpoint", "empty": b""}[damage])
    with pytest.raises(FileFormatError, match=r"es_state\.npz: the search's checkpoint cannot be read.*Delete this file"):
        search(quadratic, np.zeros(4), spec, 4, seed=3, folder=tmp_path, show_progress=False)
    ckpt.unlink()  # the fix the message gives: the search starts again and recomputes the same generations
    again = search(quadratic, np.zeros(4), spec, 4, seed=3, folder=tmp_path, show_progress=False)
    full = search(quadratic, np.zeros(4), spec, 4, seed=3, folder=tmp_path / "full", show_progress=False)
    np.testing.assert_array_equal(again.mean, full.mean)
