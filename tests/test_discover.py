"""Discovery (``mpo discover``): search spaces, the population program, recipes, a toy search with its
resume, sharding over two devices, and the found objective training a tiny LLM unchanged."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import benchmark_script
import mpo
from mpo.errors import ConfigError
from mpo.recipe import load
from mpo.search_space import SearchSpace

ROOT = Path(__file__).resolve().parents[1]
TOY = ROOT / "recipes" / "discover" / "toy.yaml"


# -- search spaces -------------------------------------------------------------------------------------


def _batch(xp=np):
    rng = np.random.default_rng(0)
    lw, ll = -rng.uniform(5, 50, 6), -rng.uniform(5, 50, 6)
    return mpo.PairBatch(xp.asarray(lw), xp.asarray(ll), ref_logp_chosen=xp.asarray(lw + 1.0),
                         ref_logp_rejected=xp.asarray(ll - 1.0), len_chosen=xp.asarray(np.full(6, 10.0)),
                         len_rejected=xp.asarray(np.full(6, 12.0)), progress=0.3)


def test_coefficient_space_is_log_space_and_exact():
    base = mpo.objective("cpo", alpha=0.5, beta=0.2)
    space = SearchSpace.coefficients(base, ["alpha", "beta"])
    np.testing.assert_allclose(space.x0, np.log([0.5, 0.2]))
    theta = space.x0 + np.array([0.3, -0.1])
    want = mpo.objective("cpo", alpha=0.5 * np.exp(0.3), beta=0.2 * np.exp(-0.1))
    np.testing.assert_allclose(space.at(theta)(_batch()), want(_batch()), rtol=1e-12)
    found = space.objective(theta)
    assert found.to_dict()["params"]["alpha"] == pytest.approx(0.5 * np.exp(0.3))
    assert mpo.objective_from_dict(json.loads(json.dumps(found.to_dict()))).params == found.params
    real = SearchSpace.coefficients(mpo.objective("simpo", beta=2.0, gamma=-1.0), ["gamma"])
    assert real.x0.tolist() == [-1.0]  # real hyper-parameters are searched as themselves


def test_coefficient_space_under_jax_vmap_matches_each_member():
    jax = pytest.importorskip("jax")
    jnp = jax.numpy
    space = SearchSpace.coefficients(mpo.objective("ta_mpo", beta=0.5, gamma=0.2), ["beta", "gamma"])
    thetas = np.stack([space.x0, space.x0 + [0.5, -0.3], space.x0 - [0.2, 1.0]])
    b = _batch(jnp)
    got = jax.jit(jax.vmap(lambda th: space.at(th)(b)))(jnp.asarray(thetas))
    for i, th in enumerate(thetas):
        np.testing.assert_allclose(np.asarray(got[i]), space.objective(th)(_batch()), rtol=2e-5)


def test_learned_space_starts_at_its_objective():
    space = SearchSpace.learned("orpo", learn=["psi", "phi_inv"], hidden=18, lam=0.3)
    assert space.dim == 2 * (3 * 18 + 1 + 2)
    np.testing.assert_allclose(space.at(space.x0)(_batch()), mpo.objective("orpo", lam=0.3)(_batch()), rtol=1e-9)


@pytest.mark.parametrize("bad, match", [
    ((mpo.objective("cpo"), ["gama"]), "no numeric hyper-parameter 'gama'"),
    ((mpo.objective("cpo"), ["length_normalize"]), "no numeric hyper-parameter"),
    ((mpo.objective("cpo", alpha=0.0), ["alpha"]), "log space"),
    ((mpo.objective("cpo"), []), "at least one"),
])
def test_coefficient_space_refuses(bad, match):
    with pytest.raises(ConfigError, match=match):
        SearchSpace.coefficients(*bad)


# -- the population program ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_data():
    from bench_mujoco.policy import PolicyConfig, init_params

    rng = np.random.default_rng(0)
    n, T, config = 8, 12, PolicyConfig(obs_size=5, action_size=2, hidden=(8, 8))
    data = {}
    for side in ("c", "r"):
        data[f"obs_{side}"] = rng.normal(size=(n, T, 5)).astype(np.float32)
        data[f"raw_{side}"] = rng.normal(size=(n, T, 2)).astype(np.float32)
        data[f"len_{side}"] = rng.integers(4, T + 1, n).astype(np.int32)
    return data, config, init_params(config, seed=0)


def test_population_trains_as_each_member_alone(tiny_data):
    """One program with theta vmapped = each member trained alone with its own objective."""
    from bench_mujoco import offline

    data, config, params = tiny_data
    space = SearchSpace.coefficients(mpo.objective("cpo", alpha=1.0, beta=0.1), ["alpha", "beta"])
    thetas = np.stack([space.x0, space.x0 + [1.0, 2.0], space.x0 - [1.0, 0.5]]).astype(np.float32)
    keys = np.asarray([[0, 1], [0, 1], [5, 7]], np.uint32)
    init = offline.initial_params(config, 3, params, 0)
    n_fns = offline.epoch_program.cache_info().misses
    pop, metrics = offline.train_agents(data, [offline.Stage(space.base, 2, space=space)], config, init, keys=keys,
                                        theta=thetas)
    assert offline.epoch_program.cache_info().misses == n_fns + 1  # one compiled program for the whole population
    assert metrics["stages"][0]["searched"]
    for i in range(3):
        alone, _ = offline.train_agents(data, [offline.Stage(space.objective(thetas[i]), 2)], config,
                                        offline.initial_params(config, 1, params, 0), keys=keys[i : i + 1])
        for k in alone:
            np.testing.assert_allclose(pop[k][i], alone[k][0], rtol=2e-4, atol=2e-6, err_msg=f"member {i}, {k}")
    assert not np.allclose(pop["policy/hidden_0/kernel"][0], pop["policy/hidden_0/kernel"][1])


def test_a_diverging_member_is_flagged_and_the_rest_train_on(tiny_data):
    from bench_mujoco import offline

    data, config, params = tiny_data
    space = SearchSpace.coefficients(mpo.objective("cpo"), ["alpha", "beta"])
    thetas = np.stack([space.x0, [np.nan, 0.0]]).astype(np.float32)
    stage = offline.Stage(space.base, 1, space=space)
    init = offline.initial_params(config, 2, params, 0)
    out, metrics = offline.train_agents(data, [stage], config, init, theta=thetas, on_non_finite="flag", where="gen 3")
    assert list(metrics["non_finite"]) == ["1"] and "gen 3" in metrics["non_finite"]["1"]
    assert np.isfinite(out["policy/hidden_0/kernel"][0]).all()
    with pytest.raises(offline.NonFiniteLoss, match="agent 1"):
        offline.train_agents(data, [stage], config, init, theta=thetas)


SHARD_SCRIPT = r"""
import json, sys, numpy as np
sys.path.insert(0, "tests")
import mpo, jax
from mpo.search_space import SearchSpace
from bench_mujoco import offline
from bench_mujoco.policy import PolicyConfig, init_params
rng = np.random.default_rng(0)
config = PolicyConfig(obs_size=5, action_size=2, hidden=(8, 8))
data = {}
for s in ("c", "r"):
    data[f"obs_{s}"] = rng.normal(size=(8, 12, 5)).astype(np.float32)
    data[f"raw_{s}"] = rng.normal(size=(8, 12, 2)).astype(np.float32)
    data[f"len_{s}"] = rng.integers(4, 13, 8).astype(np.int32)
space = SearchSpace.coefficients(mpo.objective("cpo"), ["alpha", "beta"])
theta = np.stack([space.x0 + d for d in ([0, 0], [1, 1], [-1, 0], [0.5, -1])]).astype(np.float32)
init = offline.initial_params(config, 4, init_params(config, seed=0), 0)
out, m = offline.train_agents(data, [offline.Stage(space.base, 2, space=space)], config, init, theta=theta)
print(json.dumps({"devices": m["xla_cpu"]["devices"], "kernel": np.asarray(out["policy/hidden_0/kernel"]).tolist()}))
"""


@pytest.mark.slow
def test_population_sharded_over_two_devices_gives_the_one_device_result():
    results = []
    for n in (1, 2):
        env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={n}", "JAX_PLATFORMS": "cpu"}
        p = subprocess.run([sys.executable, "-c", SHARD_SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        results.append(json.loads(p.stdout.strip().splitlines()[-1]))
    assert [r["devices"] for r in results] == [1, 2]
    np.testing.assert_allclose(results[1]["kernel"], results[0]["kernel"], rtol=1e-5, atol=1e-7)


# -- recipes ----------------------------------------------------------------------------------------------


def test_shipped_discovery_recipes_validate():
    for path in sorted((ROOT / "recipes" / "discover").glob("*.yaml")):
        r = load(path, kind="discover")
        assert r.generations >= 1, path


@pytest.mark.parametrize("override, match", [
    ("search.coefficients=[alpha, gama]", "search.coefficients.*gama"),
    ("search.hidden=10", "hidden: a multiple of 9"),
    ("strategy.population=7", "even number"),
    ("strategy.nmae=snes", "strategy.nmae: unknown key"),
    ("search.objective=null", "search.objective"),
    ("search.stages=[{objective: sft, epochs: 2}]", "no stage trains the candidate"),
    ("comparison.baselines=[{label: X, name: dpx}]", "comparison"),
    ("generations=0", "generations"),
    ("comparison.tuning={settings: [base]}", "comparison.tuning.settings.*no comparison setting 'base'"),
    ("comparison.tuning={coefficients: {DPX: [beta]}}", "comparison.tuning.coefficients.*DPX"),
    ("comparison.tuning={coefficients: {DPO: [bta]}}", "comparison.tuning.*'DPO' on 'noisy-0.3'.*bta"),
    ("comparison.tuning={seed: 1}", "comparison.tuning.seed"),
    ("comparison.tuning={generations: 0}", "generations"),
    # a learned space that learns nothing, or keys of the space not searched (they would be ignored)
    ("search={space: learned, learn: []}", r"toy\.yaml: search\.learn: names no part to learn"),
    ("search={space: learned, learn: [psi, psi]}", r"search\.learn: names a part twice"),
    ("search={space: learned, init: dpo, learn: [psi]}", r"search\.learn: .*learnable parts are g, phi_inv"),
    ("search.space=learned", r"toy\.yaml: search\.objective: only read with search\.space: coefficients"),
    ("search={space: learned, coefficients: [alpha]}", r"search\.coefficients: only read with search\.space: coeff"),
    ("search.init=cpo", r"search\.init: only read with search\.space: learned"),
    ("search.hidden=18", r"search\.hidden: only read with search\.space: learned.*search\.hidden=126"),
    ("search.learn=[psi]", r"search\.learn: only read with search\.space: learned"),
])
def test_bad_discovery_recipes_are_refused_naming_the_key(override, match):
    with pytest.raises(ConfigError, match=match):
        load(TOY, [override], kind="discover")


def test_cli_dry_run_and_bad_key_exit_2(capsys):
    from mpo.cli import main

    assert main(["discover", str(TOY), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "kind: discover" in out and "objective: self" in out  # the stage plan spelled out
    assert main(["discover", str(TOY), "strategy.popluation=8"]) == 2
    assert "strategy.popluation" in capsys.readouterr().err


# -- a toy search, end to end -------------------------------------------------------------------------------


def _toy(out, *extra):
    from bench_mujoco import discover

    return discover.run(load(TOY, [f"output_dir={out}", f"dataset.cache_dir={out.parent / 'cache'}", *extra],
                             kind="discover"), source=str(TOY))


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("discover") / "toy"
    _toy(out)
    return out


def _answer(folder):
    """A run's answer without its provenance (which names the session's time and commit)."""
    return json.loads((folder / "objective.json").read_text())["objective"]


@pytest.mark.slow
def test_toy_search_writes_a_complete_run_folder(toy_run):
    d = toy_run
    for name in ("resolved_recipe.yaml", "run.json", "space.json", "objective.json", "fitness.png", "landscape.png",
                 "table.md", "DONE", "search/es_state.npz", "search/members/gen_0001.json",
                 "search/objectives/gen_0001.json", "comparison/table.md", "comparison/DONE"):
        assert (d / name).exists(), name
    gens = [json.loads(x) for x in (d / "search" / "generations.jsonl").read_text().splitlines()]
    assert [g["generation"] for g in gens] == [0, 1]
    assert all(g["best"] >= g["median"] >= g["worst"] for g in gens)
    members = json.loads((d / "search" / "members" / "gen_0000.json").read_text())
    assert len(members["fitness"]) == 4 and members["non_finite"] == {}
    found = mpo.load_objective(d / "objective.json")
    assert found.name == "cpo"
    meta = mpo.read_objective_file(d / "objective.json")["metadata"]  # traceable when copied out of the run
    assert meta["found_by"] == "mpo discover" and meta["generations"] == 2 and meta["population"] == 4
    assert meta["git_commit"] == json.loads((d / "run.json").read_text())["git_commit"]
    done = json.loads((d / "DONE").read_text())
    assert done["verdict"]["best_baseline"] in ("SFT", "DPO")
    assert "discovered on noisy-0.3" in (d / "table.md").read_text()
    results = json.loads((d / "comparison" / "results.json").read_text())
    assert {c["objective"] for c in results["cells"]} == {"SFT", "DPO", "discovered on noisy-0.3"}
    # the comparison reads the search's datasets, with its own (fresh) seed
    recipe = (d / "comparison" / "resolved_recipe.yaml").read_text()
    assert "seed: 1" in recipe


@pytest.mark.slow
def test_compare_alone_reproduces_the_discoverys_own_comparison(toy_run, tmp_path, capsys):
    """``mpo discover RECIPE --compare FILE`` runs step 4 alone on an objective file found before: the
    same rows, seeds and datasets, so the same cells as the discovery's comparison, bit for bit."""
    from mpo.cli import main

    out = tmp_path / "again"
    args = ["discover", str(TOY), f"output_dir={out}", f"dataset.cache_dir={toy_run.parent / 'cache'}"]
    compare = ["--compare", str(toy_run / "objective.json")]
    assert main([*args, *compare]) == 0
    printed = capsys.readouterr().out
    assert "On noisy-0.3: discovered on noisy-0.3" in printed and "run folder:" in printed
    bench = tmp_path / "again-compare-objective"
    assert (bench / "DONE").exists()
    mine = json.loads((bench / "results.json").read_text())["cells"]
    theirs = json.loads((toy_run / "comparison" / "results.json").read_text())["cells"]
    key = lambda c: (c["objective"], c["setting"])  # noqa: E731
    assert {key(c): (c["mean"], c["se"]) for c in mine} == {key(c): (c["mean"], c["se"]) for c in theirs}
    # the baselines' tuning belongs to a whole discovery: refused with the key and the fix
    assert main([*args, "comparison.tuning={generations: 1}", *compare, "--dry-run"]) == 2
    assert "comparison.tuning=null" in capsys.readouterr().err


@pytest.mark.slow
def test_baselines_tuned_with_a_stated_budget_before_the_comparison(toy_run, tmp_path):
    """comparison.tuning: DPO's beta is searched like the found objective (population x generations
    runs, its own seed and run folder), SFT has nothing to tune; the comparison trains the tuned beta
    on the tuned setting, and the table states every row's budget."""
    from bench_mujoco import discover

    out = tmp_path / "tuned"
    discover.run(load(TOY, [f"output_dir={out}", f"dataset.cache_dir={toy_run.parent / 'cache'}",
                            "comparison.tuning={generations: 1}"], kind="discover"), source=str(TOY))
    tuning = json.loads((out / "tuning.json").read_text())
    assert set(tuning) == {"DPO"} and set(tuning["DPO"]) == {"noisy-0.3"}
    dpo = tuning["DPO"]["noisy-0.3"]
    assert dpo["runs"] == 4 and dpo["start"] == {"beta": 0.1} and dpo["tuned"]["beta"] != 0.1
    sub = out / dpo["folder"]
    assert (sub / "DONE").exists() and "seed: 2" in (sub / "resolved_recipe.yaml").read_text()
    assert mpo.load_objective(sub / "objective.json").params["beta"] == pytest.approx(dpo["tuned"]["beta"])
    bench = yaml.safe_load((out / "comparison" / "resolved_recipe.yaml").read_text())
    row = next(o for o in bench["objectives"] if o["label"] == "DPO")
    assert row["setting_params"]["noisy-0.3"]["beta"] == pytest.approx(dpo["tuned"]["beta"])
    table = (out / "table.md").read_text()
    assert "the found objective, 8 training runs" in table and "DPO on noisy-0.3: 4 training runs" in table
    assert "Not tuned (no numeric hyper-parameters): SFT" in table


def test_toy_search_resumes_where_it_stopped(toy_run, tmp_path, monkeypatch, capsys, caplog):
    """Killed after its first generation, the search resumes and ends where an uninterrupted one ends."""
    from bench_mujoco import discover

    def killed(*args):
        raise KeyboardInterrupt

    out = tmp_path / "toy"
    monkeypatch.setattr(discover, "plot_fitness_safe", killed)  # runs right after a generation's checkpoint
    with pytest.raises(KeyboardInterrupt):
        _toy(out, "comparison=null")
    assert not (out / "DONE").exists() and not (out / "objective.json").exists()
    assert len((out / "search" / "generations.jsonl").read_text().splitlines()) == 1
    monkeypatch.undo()
    # a damaged checkpoint stops the same command with exit 2, naming the file and the fix
    from mpo.cli import main

    ckpt = out / "search" / "es_state.npz"
    intact = ckpt.read_bytes()
    ckpt.write_bytes(intact[:100])
    assert main(["discover", str(TOY), f"output_dir={out}", f"dataset.cache_dir={out.parent / 'cache'}",
                 "comparison=null"]) == 2
    err = capsys.readouterr().err
    assert f"{ckpt}: the search's checkpoint cannot be read" in err and "Delete this file" in err
    assert not (out / "DONE").exists()
    ckpt.write_bytes(intact)
    with caplog.at_level("INFO", logger="mpo.es"):  # the resume says where it starts
        _toy(out, "comparison=null")
    assert "resuming at generation 1 of 2" in caplog.text
    want = [json.loads(x) for x in (toy_run / "search" / "generations.jsonl").read_text().splitlines()]
    got = [json.loads(x) for x in (out / "search" / "generations.jsonl").read_text().splitlines()]
    for w, g in zip(want, got, strict=True):
        assert {k: v for k, v in w.items() if k != "wall_s"} == {k: v for k, v in g.items() if k != "wall_s"}
    assert _answer(out) == _answer(toy_run)


LEARNED_TOY = ("search={space: learned, init: orpo, hidden: 9, hidden_input: squashed, params: {lam: 0.1}}",
               "strategy.sigma=0.03",
               "fitness.agents=2", "fitness.common_seeds=true", "comparison=null")


def test_learned_toy_search_with_common_seeds_resumes_where_it_stopped(tmp_path, monkeypatch):
    """The learned space (g, psi, phi^-1 from ORPO), two agents per member, common random numbers: the
    norms come from the data, every generation meets the same evaluation starts, and a search killed
    after its first generation resumes and ends where an uninterrupted one ends."""
    from bench_mujoco import discover

    whole = tmp_path / "whole"
    _toy(whole, *LEARNED_TOY)
    space = json.loads((whole / "space.json").read_text())
    assert space["kind"] == "learned" and space["dim"] == 3 * (3 * 9 + 1) + 1 + 2 + 2  # g: one skip, psi and phi^-1: two
    found = json.loads((whole / "objective.json").read_text())["objective"]["params"]
    g_scale = found["g"]["learned"]["input"]["scale"]
    assert found["g"]["learned"]["input"]["shift"] == 0.0 and g_scale > 10  # margins of 40-step trajectories
    assert found["psi"]["learned"]["input"]["scale"] > 10
    assert {found[p]["learned"]["hidden_input"] for p in ("g", "psi", "phi_inv")} == {"squashed"}
    members = [json.loads((whole / "search" / "members" / f"gen_{g:04d}.json").read_text()) for g in (0, 1)]
    assert members[0]["agents_per_member"] == 2 and len(members[0]["fitness"]) == 4
    assert members[0]["eval_seed"] == members[1]["eval_seed"]  # the same starts in every generation
    assert (whole / "learned.png").stat().st_size > 10_000  # the found g', psi', phi^-1' beside the known ones
    near = json.loads((whole / "closest.json").read_text())["closest"]
    assert set(near) >= {"ORPO (lam 0.1)", "LPO (lam 1)", "the search's start"} and max(near.values()) <= 1 + 1e-9
    start_slopes = json.loads((whole / "closest.json").read_text())["slopes"]["start"]  # ORPO: log sigmoid, log, logit
    assert start_slopes["psi"]["median"] == pytest.approx(1.0, abs=1e-4) and start_slopes["g_misordered"]["median"] > 0.5

    def killed(*args):
        raise KeyboardInterrupt

    out = tmp_path / "resumed"
    monkeypatch.setattr(discover, "plot_fitness_safe", killed)
    with pytest.raises(KeyboardInterrupt):
        _toy(out, *LEARNED_TOY)
    monkeypatch.undo()
    _toy(out, *LEARNED_TOY)
    strip = lambda d: [{k: v for k, v in json.loads(x).items() if k != "wall_s"}  # noqa: E731
                       for x in (d / "search" / "generations.jsonl").read_text().splitlines()]
    assert strip(out) == strip(whole)
    assert _answer(out) == _answer(whole)


def test_closest_known_objective_by_gradient_field():
    """An objective's field is closest to itself (cosine 1), also rescaled (Adam cannot tell), and CPO with
    beta near 0 is nearest SFT on pairs whose margins saturate log sigmoid."""
    from bench_mujoco.found import closest

    rng = np.random.default_rng(0)
    logps = rng.normal(-3000.0, 2000.0, (64, 2))
    lengths = np.full((64, 2), 900.0)
    near = closest(mpo.objective("cpo", alpha=2.0, beta=0.1), logps, lengths,
                   {"CPO": mpo.objective("cpo", alpha=1.0, beta=0.05), "SFT": mpo.objective("sft"),
                    "LPO": mpo.objective("lpo", lam=1.0)})
    assert near["CPO"] == pytest.approx(1.0, abs=1e-6) and near["SFT"] > near["LPO"]
    assert list(near)[0] == "CPO"


def test_member_keys_for_several_agents_and_common_seeds():
    import jax

    from bench_mujoco import discover

    keys = np.asarray(jax.random.key_data(jax.random.split(jax.random.key(0), 2)), np.uint32)
    pairs = np.concatenate([keys, keys])  # antithetic partners (i, i + 2) share a key
    assert discover.agent_keys(pairs, 1) is pairs
    three = discover.agent_keys(pairs, 3)
    assert three.shape == (12, 2) and len({tuple(k) for k in three}) == 6  # each member's agents differ
    np.testing.assert_array_equal(three[:6], three[6:])  # partners' agents share theirs
    r = load(TOY, ["fitness.common_seeds=true"], kind="discover")
    k1, s1 = discover.common_keys(r, 4)
    k2, s2 = discover.common_keys(r, 4)
    np.testing.assert_array_equal(k1, k2)
    assert s1 == s2 and len({tuple(k) for k in k1}) == 1  # every member, every generation: one key
    assert discover.common_keys(load(TOY, ["seed=5"], kind="discover"), 4)[1] != s1


@pytest.mark.slow
def test_found_objective_trains_a_tiny_llm_unchanged(toy_run, tmp_path):
    pytest.importorskip("trl")
    import llm_helpers as H

    from mpo.cli import main

    model = H.save_tiny_model(tmp_path / "tiny-llama")
    rows = H.write_rows(tmp_path / "prefs.jsonl", n=16, seed=0)
    out = tmp_path / "llm-run"
    recipe = H.tiny_recipe(model, rows, out, {"file": str(toy_run / "objective.json")},
                           [{"name": "po", "kind": "po", "epochs": 1, "learning_rate": 1e-3}])
    assert main(["train", str(H.write_recipe(tmp_path / "found.yaml", recipe))]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["objectives"]["po"] == mpo.load_objective(toy_run / "objective.json").to_dict()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_search_as_one(toy_run, tmp_path):
    """Two processes (jax.distributed over gloo on CPU), each training half the members, make the same
    search as one process: the same fitnesses and the same answer."""
    out, port = tmp_path / "toy2", _free_port()
    env = {**os.environ, "TQDM_DISABLE": "1"}
    cmd = [sys.executable, "-m", "mpo.cli", "discover", str(TOY), f"output_dir={out}", "comparison=null",
           f"dataset.cache_dir={toy_run.parent / 'cache'}", "--coordinator", f"localhost:{port}", "--num-processes", "2"]
    procs = [subprocess.Popen([*cmd, "--process-id", str(i)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for i in (0, 1)]
    logs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], logs[0][-3000:] + logs[1][-3000:]
    want = [json.loads(x) for x in (toy_run / "search" / "generations.jsonl").read_text().splitlines()]
    got = [json.loads(x) for x in (out / "search" / "generations.jsonl").read_text().splitlines()]
    for w, g in zip(want, got, strict=True):
        assert {k: v for k, v in w.items() if k != "wall_s"} == {k: v for k, v in g.items() if k != "wall_s"}
    assert _answer(out) == _answer(toy_run)
    assert json.loads((out / "search" / "members" / "gen_0000.json").read_text())["processes"] == 2


def test_budget_text_says_why_each_baseline_was_not_tuned():
    """A row left out on purpose (an empty coefficient list) is not reported as having nothing to tune."""
    from bench_mujoco.discover import budget_text

    r = load(TOY, ["comparison.tuning={coefficients: {DPO: []}}"], kind="discover")
    text = budget_text(r, {"CPO": {"noisy-0.3": {"start": {"beta": 0.1}, "tuned": {"beta": 0.2}, "runs": 4}}})
    assert "- CPO on noisy-0.3: 4 training runs (beta 0.1 -> 0.2)." in text
    assert "as the recipe asks (comparison.tuning.coefficients lists none): DPO." in text
    assert "Not tuned (no numeric hyper-parameters): SFT." in text
    assert "not tuned here" not in budget_text(r, {"CPO": {}}) and "not tuned here" in budget_text(r, {})


def test_fitness_noise_gradient_field_change_on_the_toy(tmp_path, capsys):
    """benchmarks/fitness_noise.py --gradient-only through the search's own preparation: at toy scale
    (margins of tens of nats) a squashed learned space moves the gradient field at sigma 0.03, and the
    change grows with sigma."""
    fitness_noise = benchmark_script("fitness_noise")
    change = {}
    for sigma in (0.01, 0.1):
        assert fitness_noise.main(["--recipe", str(TOY), "-K", "3", "--gradient-only", f"output_dir={tmp_path / 'x'}",
                                   f"dataset.cache_dir={tmp_path / 'cache'}", LEARNED_TOY[0], f"strategy.sigma={sigma}"]) == 0
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert out["sigma"] == sigma and len(out["gradient_field_change"]) == 3
        change[sigma] = np.array(out["gradient_field_change"])
    assert np.all(change[0.01] > 0) and np.all(np.isfinite(change[0.1]))
    assert np.mean(change[0.1]) > np.mean(change[0.01])


def test_fitness_noise_measures_at_an_answer_and_refuses_another_space(tmp_path, capsys):
    """benchmarks/fitness_noise.py --at FILE measures at a learned answer's point instead of the start (the
    same directions give another gradient field change there), and a coefficient-space file is refused
    with its name and exit 2."""
    from bench_mujoco.discover import load_recipe, prepare
    from bench_mujoco.discover_recipe import resolved
    from mpo.objective_file import save_objective

    fitness_noise = benchmark_script("fitness_noise")
    overrides = [f"output_dir={tmp_path / 'x'}", f"dataset.cache_dir={tmp_path / 'cache'}", *LEARNED_TOY]
    p = prepare(resolved(load_recipe(TOY, overrides), str(TOY)), str(TOY))
    theta = np.array(p.space.x0, np.float64)
    theta[2 * 9] = 1.0  # g's first hidden output weight (after w_in and b_in, 9 units each): g bent off log sigmoid
    save_objective(p.space.objective(theta), tmp_path / "moved.json")
    read = {}
    for at in (None, tmp_path / "moved.json"):
        args = ["--recipe", str(TOY), "-K", "3", "--gradient-only", *(["--at", str(at)] if at else []), *overrides]
        assert fitness_noise.main(args) == 0
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert out["at"] == (str(at) if at else None)
        read[at is None] = np.array(out["gradient_field_change"])
    assert np.all(np.isfinite(read[False])) and not np.allclose(read[False], read[True])
    cpo_file = ROOT / "recipes" / "discover" / "found" / "tla-noisy03-cpu.json"
    assert fitness_noise.main(["--recipe", str(TOY), "--gradient-only", "--at", str(cpo_file), *overrides]) == 2
    assert "tla-noisy03-cpu.json: cpo has no learned part" in capsys.readouterr().err


def test_null_search_places_an_answer_in_the_pure_noise_distribution(tmp_path, capsys):
    """benchmarks/null_search.py on the toy learned space: pure-noise searches move from the start (their
    readings computed by ``bench_mujoco.found.slopes``), an answer moved beyond their reach (the SFT
    term's weight and g's skip set to 3) gets the smallest p-value a sample of that size can give, the
    start reads as its known functions (log sigmoid: g' below 1/2 on ordered pairs, above on misordered;
    psi' and phi^-1' 1), and a coefficient-space file is refused with its name."""
    from bench_mujoco.discover import load_recipe, prepare
    from bench_mujoco.discover_recipe import resolved
    from mpo.objective_file import save_objective

    null_search = benchmark_script("null_search")
    overrides = [f"output_dir={tmp_path / 'x'}", f"dataset.cache_dir={tmp_path / 'cache'}", *LEARNED_TOY]
    p = prepare(resolved(load_recipe(TOY, overrides), str(TOY)), str(TOY))
    theta = np.array(p.space.x0, np.float64)
    g_size = 3 * 9 + 1 + 1  # w_in, b_in, w_out (9 units each), bias, one skip (log sigmoid)
    theta[g_size - 1] = 3.0  # g's skip
    theta[g_size + 3 * 9 + 1] = 3.0  # psi's log skip
    save_objective(p.space.objective(theta), tmp_path / "moved.json")
    out = tmp_path / "null"
    assert null_search.main(["--recipe", str(TOY), "--answer", str(tmp_path / "moved.json"), "--searches", "4",
                             "--out", str(out), *overrides]) == 0
    res = json.loads((out / "null.json").read_text())
    assert len(res["null_rows"]) == 4 and all(r["displacement"] > 0 for r in res["null_rows"])
    start = res["start"]
    assert start["displacement"] == 0 and start["psi_median"] == pytest.approx(1.0, abs=1e-4)
    assert start["g_ordered_median"] < 0.5 < start["g_misordered_median"]
    moved = res["answers"]["moved"]
    assert moved["psi_median"]["value"] == pytest.approx(3.0, abs=1e-3)
    assert moved["psi_median"]["p_high"] == pytest.approx(1 / 5) and moved["psi_median"]["quantile"] == 1.0
    assert moved["g_misordered_median"]["value"] > 1.5 and moved["g_misordered_median"]["p_high"] == pytest.approx(1 / 5)
    assert "| psi' (median over the log-likelihoods) |" in capsys.readouterr().out
    assert null_search.answer_labels(["a/run1/objective.json", "b/run1/objective.json", "found/x.json"]) == [
        ("run1", "a/run1/objective.json"), ("run1 (2)", "b/run1/objective.json"), ("x", "found/x.json")]
    if (out / "null.png").exists():
        assert (out / "null.png").stat().st_size > 10_000
    cpo_file = ROOT / "recipes" / "discover" / "found" / "tla-noisy03-cpu.json"
    assert null_search.main(["--recipe", str(TOY), "--answer", str(cpo_file), "--searches", "2", *overrides]) == 2
    assert "tla-noisy03-cpu.json: cpo has no learned part" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:  # a spread needs two searches
        null_search.main(["--recipe", str(TOY), "--searches", "1", *overrides])
    assert stop.value.code == 2 and "--searches: at least 2" in capsys.readouterr().err


def test_es_signal_follows_a_plane_it_sees_and_not_one_it_does_not(tmp_path, capsys):
    """benchmarks/es_signal.py: the recipe's Open-ES on a plane plus noise follows the plane's gradient
    when a pair sees it clearly (SNR 10: cosine well above the 1/sqrt(d) a blind search gets) and not
    at SNR 0; the estimate it prints beside the simulation is the formula of docs/discovery.md."""
    es_signal = benchmark_script("es_signal")
    assert es_signal.predicted_cosine(8, 20, 0.1, 332) == pytest.approx(np.sqrt(16 / (16 + 332 * 1.1)))
    assert es_signal.predicted_cosine(8, 20, 0.0, 332) == 0.0
    out = tmp_path / "sim.json"
    assert es_signal.main(["--recipe", str(TOY), "--dim", "20", "--population", "8", "--generations", "10",
                           "--snr", "0", "10", "--seeds", "3", "--out", str(out)]) == 0
    cells = {c["snr"]: c for c in json.loads(out.read_text())["cells"]}
    assert cells[10.0]["cosine_mean"] > 0.4 and min(cells[10.0]["cosines"]) > 0.3
    assert abs(cells[0.0]["cosine_mean"]) < 0.35 and cells[0.0]["agents"] == 80
    assert "| 10 | 8 | 10 | 80 |" in capsys.readouterr().out
    with pytest.raises(SystemExit) as stop:  # an odd population has no antithetic pairs
        es_signal.main(["--recipe", str(TOY), "--dim", "20", "--population", "7"])
    assert stop.value.code == 2 and "--population 7 (an even number" in capsys.readouterr().err


def test_fitness_noise_pair_snr_interval_covers_the_truth_and_says_when_there_is_no_signal():
    """The one-way ANOVA of antithetic differences (benchmarks/fitness_noise.py): with a known signal
    the 95% interval of the SNR covers it in about 95% of draws; with none, "no signal" is not
    rejected more often than 5%, and few directions give a wide interval (what the docs quote)."""
    fitness_noise = benchmark_script("fitness_noise")
    rng = np.random.default_rng(0)
    covered, rejected, widths = 0, 0, []
    for _ in range(400):
        d = rng.normal(0, 0.5, (12, 1)) + rng.normal(0, 1, (12, 3))  # true snr 0.25
        lo, hi = fitness_noise.pair_snr(d)["snr_95"]
        covered += lo <= 0.25 <= hi
        null = fitness_noise.pair_snr(rng.normal(0, 1, (6, 3)))
        rejected += null["p_no_signal"] < 0.05
        widths.append(null["snr_95"][1])
    assert 0.90 <= covered / 400 <= 0.99
    assert rejected / 400 <= 0.09
    assert np.median(widths) > 0.2  # 6 directions x 3 repeats cannot resolve a small SNR


def test_fitness_noise_repeat_agreement_recovers_the_snr_and_the_gradient_direction():
    """Two repeats of K antithetic differences with a known SNR: the correlation between repeats is
    snr / (1 + snr) within its interval, and the two gradient estimates point the same way; with no
    signal, the cosine is of the order of 1 / sqrt(min(K, dim)) and the SNR's interval reaches about 0."""
    fitness_noise = benchmark_script("fitness_noise")
    rng = np.random.default_rng(1)
    K, dim = 400, 50
    eps = rng.standard_normal((K, dim))
    truth = rng.standard_normal(dim)
    signal = eps @ truth / np.linalg.norm(truth)  # the slope along each direction, sd 1
    d = signal[:, None] + rng.normal(0, 1, (K, 2))  # snr 1: correlation 0.5
    a = fitness_noise.repeat_agreement(d, eps)
    lo, hi = a["correlation_95"]
    assert lo < 0.5 < hi and hi - lo < 0.2
    assert a["snr_95"][0] < 1.0 < a["snr_95"][1]
    assert a["gradient_cosine"] > 0.8
    null = fitness_noise.repeat_agreement(rng.normal(0, 1, (K, 2)), eps)
    assert abs(null["gradient_cosine"]) < 4 * null["cosine_sd_no_signal"]
    assert null["correlation_95"][0] < 0.1 and null["snr_95"][0] < 0.11  # no signal: its interval reaches ~0
    # fewer directions than dimensions: the estimates live in the K directions' span, sd 1 / sqrt(K)
    eps64 = rng.standard_normal((64, 332))
    cos = [fitness_noise.repeat_agreement(rng.normal(0, 1, (64, 2)), eps64)["gradient_cosine"] for _ in range(300)]
    sd = fitness_noise.repeat_agreement(rng.normal(0, 1, (64, 2)), eps64)["cosine_sd_no_signal"]
    assert sd == pytest.approx(1 / 8) and 0.8 * sd < np.std(cos) < 1.25 * sd


def test_judge_needs_more_than_two_combined_standard_errors_and_a_diverged_row_beats_nothing():
    from bench_mujoco.discover import judge

    cells = [{"setting": "noisy", "objective": "SFT", "mean": 1000.0, "se": 30.0, "n_agents": 16},
             {"setting": "noisy", "objective": "found", "mean": 1100.0, "se": 40.0, "n_agents": 16},
             {"setting": "base", "objective": "DPO", "mean": 5000.0, "se": 1.0, "n_agents": 16}]
    v = judge({"cells": cells}, "noisy", "found")  # +100 against 2 x hypot(30, 40) = 100: not more
    assert v["beats_best_baseline"] is False and v["best_baseline"] == "SFT" and v["two_se"] == pytest.approx(100.0)
    assert "within two combined standard errors (100)" in v["text"] and not v["worse_than_best_baseline"]
    cells[1]["mean"] = 1100.5
    v = judge({"cells": cells}, "noisy", "found")
    assert v["beats_best_baseline"] is True and "above it by more than two" in v["text"]
    cells[1]["mean"] = 899.5
    v = judge({"cells": cells}, "noisy", "found")
    assert v["worse_than_best_baseline"] is True and "-100, below it by more than two" in v["text"]
    gone = {"cells": [cells[0]], "diverged": [{"setting": "noisy", "objective": "found", "cell": "cells/noisy/found",
                                               "reason": "agent 3: the loss or its gradient is not finite"}]}
    v = judge(gone, "noisy", "found")
    assert v["beats_best_baseline"] is False and v["diverged"] and "agent 3" in v["text"]
    # the other settings compared: no worse than their best by more than two combined SE (the goal's other half)
    cells.append({"setting": "base", "objective": "found", "mean": 4700.0, "se": 100.0, "n_agents": 16})
    v = judge({"cells": cells}, "noisy", "found")
    assert v["worse_than_best_baseline"] is True and v["other_settings"]["base"]["worse_than_best_baseline"] is True
    assert v["other_settings"]["base"]["best_baseline"] == "DPO" and "\n\nOn base: found 4700" in v["text"]
    cells[-1]["mean"] = 4900.0
    assert judge({"cells": cells}, "noisy", "found")["other_settings"]["base"]["worse_than_best_baseline"] is False
    # a comparison that leaves the searched setting out gives no verdict on it, and reads the others
    v = judge({"cells": [c for c in cells if c["setting"] == "base"]}, "mixed", "found")
    assert v["beats_best_baseline"] is None and v["text"].startswith("Not compared on mixed")
    assert "diverged" not in v["text"] and "base" in v["other_settings"]
