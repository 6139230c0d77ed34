"""Task definitions and the native engine (numpy only, no JAX compilation): fast."""

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("brax")

from mpo.errors import ConfigError  # noqa: E402


def test_registry_and_errors():
    from bench_mujoco.tasks import TASKS, get_task

    assert set(TASKS) >= {"ant", "tla", "hopper"}
    with pytest.raises(ConfigError, match="Did you mean 'tla'"):
        get_task("tlaa")
    with pytest.raises(ConfigError, match="leg_penalty"):
        get_task("tla", leg_penalti=1.0)
    assert get_task("tla", leg_penalty=2.5).leg_penalty == 2.5
    assert get_task("tla").leg_penalty > 0 and get_task("ant").leg_penalty == 0


@pytest.mark.parametrize("key, value, match", [
    ("leg_penalty", "4", r"task 'tla', parameter 'leg_penalty': expected a value like its default .*got '4' "
                         r"\(numbers unquoted"),
    ("leg_penalty", True, r"parameter 'leg_penalty'.*got True"),
    ("frame_skip", 2.5, r"parameter 'frame_skip'.*got 2.5"),
    ("healthy_z_range", [0.2], r"parameter 'healthy_z_range'.*got \[0.2\]"),
    ("healthy_z_range", [0.2, "1"], r"parameter 'healthy_z_range'"),
    ("reset_qvel_noise", 1, r"parameter 'reset_qvel_noise'"),
])
def test_task_parameters_of_the_wrong_kind_are_refused(key, value, match):
    from bench_mujoco.tasks import get_task
    from mpo.errors import ConfigError

    with pytest.raises(ConfigError, match=match):
        get_task("tla", **{key: value})


def test_task_parameters_take_their_default_kind():
    from bench_mujoco.tasks import get_task

    t = get_task("tla", leg_penalty=4, healthy_z_range=[0.3, 1.0], frame_skip=5)
    assert t.leg_penalty == 4.0 and isinstance(t.leg_penalty, float)
    assert t.healthy_z_range == (0.3, 1.0) and t.frame_skip == 5


def test_a_task_parameter_given_as_text_in_a_recipe_exits_2(capsys):
    from pathlib import Path

    from mpo.cli import main

    quick = Path(__file__).resolve().parents[1] / "recipes" / "mujoco" / "quickstart.yaml"
    assert main(["validate", str(quick), "--set", 'task_params={leg_penalty: "4"}']) == 2
    out = capsys.readouterr()
    assert "quickstart.yaml: task_params: task 'tla', parameter 'leg_penalty'" in out.out + out.err


def test_task_round_trips_through_dict():
    from bench_mujoco.tasks import get_task, task_from_dict

    for name in ("ant", "tla", "hopper"):
        t = get_task(name)
        assert task_from_dict(t.to_dict()) == t
    t = get_task("tla", leg_penalty=1.5)
    assert task_from_dict(t.to_dict()) == t


@pytest.mark.parametrize("name,obs,act,frames,dt", [("ant", 27, 8, 5, 0.05), ("tla", 27, 8, 5, 0.05),
                                                    ("hopper", 11, 3, 4, 0.008)])
def test_sizes_match_brax(name, obs, act, frames, dt):
    from bench_mujoco.native import NativeEngine

    with NativeEngine(name, nthread=1) as eng:
        s = eng.reset(np.random.default_rng(0), 3)
        assert eng.observe(s).shape == (3, obs)
        assert eng.nu == act and eng.task.frame_skip == frames
        assert eng.task.dt == pytest.approx(dt)


def test_ant_options_are_brax_mjx_options():
    """The model both engines step carries the solver options brax's Ant uses for backend='mjx'."""
    import mujoco

    from bench_mujoco.tasks import get_task

    m = get_task("ant").mj_model()
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert m.opt.iterations == 1 and m.opt.ls_iterations == 4
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    # fresh copies: changing one does not change the next
    m.opt.iterations = 9
    assert get_task("ant").mj_model().opt.iterations == 1


@pytest.mark.parametrize("name", ["ant", "hopper"])
def test_torso_map_matches_mujoco_kinematics(name):
    import mujoco

    from bench_mujoco.tasks import get_task

    task = get_task(name)
    m = task.mj_model()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(10):
        d.qpos[:] = task.init_qpos() + rng.uniform(-0.5, 0.5, m.nq)
        mujoco.mj_normalizeQuat(m, d.qpos)
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(task.torso_pos(np, d.qpos), d.xpos[1], atol=1e-12)


def test_tla_penalty_is_leg_four_effort():
    """TLA reward = Ant reward - leg_penalty * (a_hip4^2 + a_ankle4^2); actuators 0 and 1 drive leg 4."""
    import mujoco

    from bench_mujoco.tasks import get_task

    ant, tla = get_task("ant"), get_task("tla")
    m = tla.mj_model()
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[i, 0]) for i in tla.penalised_actuators]
    assert names == ["hip_4", "ankle_4"]
    rng = np.random.default_rng(0)
    x0, x1 = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    x1[:, 2] = 0.5
    q, qd, a = rng.normal(size=(5, 15)), rng.normal(size=(5, 14)), rng.uniform(-1, 1, (5, 8))
    r_ant = ant.step_terms(np, x0, x1, q, qd, a)
    r_tla = tla.step_terms(np, x0, x1, q, qd, a)
    np.testing.assert_allclose(r_ant["reward"] - r_tla["reward"], tla.leg_penalty * (a[:, 0] ** 2 + a[:, 1] ** 2))
    # only leg 4's actions matter for the penalty
    b = a.copy()
    b[:, 2:] = 0.0
    np.testing.assert_allclose(tla.step_terms(np, x0, x1, q, qd, b)["leg_cost"], r_tla["leg_cost"])
    # brax Ant's reward: forward velocity + 1 - 0.5 sum a^2; healthy z in [0.2, 1.0]
    np.testing.assert_allclose(r_ant["reward"], (x1[:, 0] - x0[:, 0]) / 0.05 + 1 - 0.5 * (a ** 2).sum(1))
    x1[0, 2], x1[1, 2] = 0.1, 1.1
    done = ant.step_terms(np, x0, x1, q, qd, a)["done"]
    assert done.tolist() == [1.0, 1.0, 0.0, 0.0, 0.0]


def test_native_engine_equals_plain_mujoco_loop():
    """The batched rollout engine reproduces a plain mj_step loop that reads MuJoCo's xpos (brax's
    bookkeeping) and carries MjData's own warm start: the engine's state handling is exact."""
    import mujoco

    from bench_mujoco.native import NativeEngine

    for name in ("ant", "hopper"):
        with NativeEngine(name, nthread=2) as eng:
            task, m = eng.task, eng.model
            rng = np.random.default_rng(1)
            s = eng.reset(rng, 3)
            acts = rng.uniform(-1, 1, (20, 3, m.nu))
            ref_r, ref_obs = [], []
            for i in range(3):
                d = mujoco.MjData(m)
                d.qpos[:], d.qvel[:] = s.qpos[i], s.qvel[i]
                mujoco.mj_forward(m, d)
                rs, os_ = [], []
                for t in range(20):
                    x0 = d.xpos[1].copy()
                    d.ctrl[:] = acts[t, i]
                    for _ in range(task.frame_skip):
                        mujoco.mj_step(m, d)
                    terms = task.step_terms(np, x0, d.xpos[1], d.qpos, d.qvel, acts[t, i])
                    rs.append(terms["reward"]), os_.append(task.observation(np, d.qpos, d.qvel, d.xpos[1]))
                ref_r.append(rs), ref_obs.append(os_)
            for t in range(20):
                s, obs, terms = eng.step(s, acts[t])
                np.testing.assert_allclose(terms["reward"], np.array(ref_r)[:, t], atol=1e-9)
                np.testing.assert_allclose(obs, np.array(ref_obs)[:, t], atol=1e-9)


def test_run_episodes_masks_after_termination():
    from bench_mujoco.native import NativeEngine, run_episodes

    with NativeEngine("hopper", nthread=1) as eng:
        # a policy that throws the hopper over: episodes end early
        res = run_episodes(eng, lambda obs, rng: (np.ones((len(obs), 3)), None), 4,
                           np.random.default_rng(0), episode_length=200, record=True)
    assert (res["length"] < 200).all()
    for i, L in enumerate(res["length"]):
        assert (res["reward"][L:, i] == 0).all()
        assert res["return"][i] == pytest.approx(res["reward"][:L, i].sum())
    assert res["obs"].shape == (201, 4, 11)


@pytest.mark.parametrize("name", ["ant", "tla", "hopper"])
def test_task_definitions_are_strict_json_and_round_trip(name):
    """Manifests are written with allow_nan=False: Hopper's unbounded healthy z must not be inf there."""
    import json

    from bench_mujoco.tasks import get_task, task_from_dict

    t = get_task(name)
    text = json.dumps(t.to_dict(), allow_nan=False)
    assert task_from_dict(json.loads(text)) == t


def test_loading_a_task_prints_nothing_about_warp():
    """mujoco.mjx prints "Failed to import warp" (an optional GPU backend) when brax first imports it; a
    newcomer reads that as an error, so the bench drops those lines (bench_mujoco.import_brax)."""
    import subprocess
    import sys

    code = "from bench_mujoco.tasks import get_task; get_task('tla').mj_model(); print('loaded')"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "loaded" and "warp" not in r.stderr.lower()
