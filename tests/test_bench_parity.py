"""Engine parity: the ``mjx`` engine (brax on MJX) and the ``mujoco`` engine (native rollout) compute the
same task from the same start states and actions.

Measured on this machine (mujoco/mjx 3.3.7, jax 0.9.2; figures in docs/bench.md):
* Hopper (brax's options: Newton, 4 iterations, 50 line-search steps, i.e. converged): the engines agree
  to float32 rounding: qpos within ~1e-5 and rewards within ~2e-5 after 100 free-running steps.
* Ant (brax's MJX options: 1 Newton iteration, 4 line-search steps): one env step from the same state,
  warm start and action: qpos differs by median 3e-7, 99th percentile 1.7e-2, max 5e-2; reward by median
  4e-6, 99th percentile 0.08, max 0.4 (the large ones at contact changes), because the two solvers stop
  at different unconverged points. With a converged solver the
  same code agrees to 1e-9 (``test_ant_converged_solver_agrees_exactly``), so the gap is the solver
  settings brax chose, not our task code. Ant trajectories are chaotic, so beyond one step parity is
  statistical: the mean paired return difference of a fixed policy is within 3 standard errors of 0.
* Our MJX env computes brax's stock ``Ant``/``Hopper`` observation, reward and done on the same physics
  states (to 1e-6): the task definitions reproduce brax's environments.
"""

import numpy as np
import pytest

pytest.importorskip("brax")
pytest.importorskip("mujoco")

pytestmark = pytest.mark.slow

N_ENVS = 48
HORIZON = 100

# Tolerances (measured values in the module docstring, with margin).
# Ant, one env step from the same MJX state (4528 steps along 48 trajectories of a linear policy), measured:
# |qpos| median 3e-7, 99% 1.7e-2, max 5.2e-2; |obs| median 1e-6; |reward| median 4e-6, 99% 7.6e-2, max 0.39.
ANT_ONE_STEP = {"qpos_q99": 0.05, "qpos_max": 0.2, "obs_median": 1e-4, "reward_median": 1e-3, "reward_q99": 0.3}
HOPPER_FREE_RUN = {"qpos_max": 1e-3, "obs_max": 1e-3, "reward_max": 1e-3}


def linear_policy(task, seed=0, scale=0.5):
    rng = np.random.default_rng(seed)
    W = rng.normal(0.0, scale / np.sqrt(task.obs_size), (task.obs_size, task.action_size))
    b = rng.normal(0.0, 0.1, task.action_size)
    return W, b


def run_mjx(task_name, q0, qd0, W, b, horizon, options=None, x64=False):
    """Free-run our MJX env under the linear policy; also brax's stock env's obs/reward/done computed on
    our physics states. One compiled program per call."""
    import jax
    import jax.numpy as jp
    from brax.envs.ant import Ant
    from brax.envs.hopper import Hopper

    from bench_mujoco.mjx_env import make_env

    kw = {"options": options} if options else {}
    env = make_env(task_name, **kw)
    stock = (Hopper if task_name == "hopper" else Ant)(backend="mjx")
    dt = jp.float64 if x64 else jp.float32

    def stock_eval(state, ps1, a):
        stock.pipeline_step = lambda ps, act: ps1  # stock reward/obs/done on our physics
        out = stock.step(state.replace(metrics={}), a)
        return out.obs, out.reward, out.done

    def run(q0, qd0, W, b):
        st = jax.vmap(env.reset_to)(q0, qd0)

        def body(st, _):
            a = jp.tanh(st.obs @ W + b)
            nxt = jax.vmap(env.step)(st, a)
            so, sr, sd = jax.vmap(stock_eval)(st, nxt.pipeline_state, a)
            ps = nxt.pipeline_state
            out = {"q": ps.q, "qd": ps.qd, "warm": ps.qacc_warmstart, "x": ps.x.pos[:, 0], "obs": nxt.obs,
                   "reward": nxt.reward, "done": nxt.done, "stock_obs": so, "stock_reward": sr, "stock_done": sd,
                   "action": a}
            return nxt, out

        return jax.lax.scan(body, st, None, length=horizon)[1]

    out = jax.jit(run)(jp.asarray(q0, dt), jp.asarray(qd0, dt), jp.asarray(W, dt), jp.asarray(b, dt))
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def run_native(task_name, q0, qd0, W, b, horizon, options=None):
    from bench_mujoco.native import NativeEngine

    kw = {"options": options} if options else {}
    with NativeEngine(task_name, **kw) as eng:
        s = eng.state_at(q0, qd0)
        obs = eng.observe(s)
        out = {k: [] for k in ("q", "obs", "reward", "done")}
        for _ in range(horizon):
            s, obs, terms = eng.step(s, np.tanh(obs @ W + b))
            out["q"].append(s.qpos), out["obs"].append(obs)
            out["reward"].append(terms["reward"]), out["done"].append(terms["done"])
    return {k: np.stack(v) for k, v in out.items()}


def episode_returns(reward, done):
    """Sum of rewards up to and including the first done (T, n) -> (n,)."""
    alive = np.cumprod(np.concatenate([np.ones((1, done.shape[1])), 1.0 - done[:-1]]), axis=0)
    return (reward * alive).sum(0)


def starts(task_name, n, seed):
    """Start states from the task's reset distribution, rounded to float32 (what MJX holds)."""
    from bench_mujoco.native import NativeEngine

    with NativeEngine(task_name, nthread=1) as eng:
        s = eng.reset(np.random.default_rng(seed), n)
    return s.qpos.astype(np.float32).astype(np.float64), s.qvel.astype(np.float32).astype(np.float64)


@pytest.fixture(scope="module")
def ant_runs():
    from bench_mujoco.tasks import get_task

    task = get_task("ant")
    q0, qd0 = starts("ant", N_ENVS, seed=1)
    W, b = linear_policy(task, seed=2, scale=0.1)  # keeps the ant up (on its legs, in contact) ~93 steps
    return task, q0, qd0, W, b, run_mjx("ant", q0, qd0, W, b, HORIZON), run_native("ant", q0, qd0, W, b, HORIZON)


@pytest.fixture(scope="module")
def hopper_runs():
    from bench_mujoco.tasks import get_task

    task = get_task("hopper")
    q0, qd0 = starts("hopper", N_ENVS, seed=3)
    W, b = linear_policy(task, seed=4, scale=0.3)  # hops ~96 steps before falling
    return task, q0, qd0, W, b, run_mjx("hopper", q0, qd0, W, b, HORIZON), run_native("hopper", q0, qd0, W, b, HORIZON)


@pytest.mark.parametrize("which", ["ant", "hopper"])
def test_our_mjx_env_computes_brax_stock_env(which, ant_runs, hopper_runs):
    m = (ant_runs if which == "ant" else hopper_runs)[-2]
    np.testing.assert_allclose(m["obs"], m["stock_obs"], atol=1e-6, rtol=0)
    np.testing.assert_allclose(m["reward"], m["stock_reward"], atol=1e-4, rtol=1e-6)
    np.testing.assert_array_equal(m["done"], m["stock_done"])


def test_ant_one_step_agrees_within_measured_tolerance(ant_runs):
    """Native one env step from each MJX state (qpos, qvel, warm start, torso) along MJX's trajectories,
    compared with MJX's next state: the per-step engine difference under brax's Ant solver options."""
    from bench_mujoco.native import NativeEngine, NativeState

    task, q0, qd0, W, b, m, _ = ant_runs
    alive = episode_alive(m["done"])
    with NativeEngine("ant") as eng:
        dq, dobs, drew = [], [], []
        for t in range(HORIZON - 1):
            idx = alive[t + 1] > 0
            if not idx.any():
                break
            s = NativeState(m["q"][t][idx], m["qd"][t][idx], m["warm"][t][idx], m["x"][t][idx],
                            np.zeros(int(idx.sum())))
            nxt, obs, terms = eng.step(s, m["action"][t + 1][idx])
            dq.append(np.abs(nxt.qpos - m["q"][t + 1][idx]).max(-1))
            dobs.append(np.abs(obs - m["obs"][t + 1][idx]).ravel())
            drew.append(np.abs(terms["reward"] - m["reward"][t + 1][idx]))
    dq, dobs, drew = (np.concatenate(x) for x in (dq, dobs, drew))
    ONE_STEP_MEASURED.update(qpos=np.quantile(dq, [0.5, 0.99, 1.0]).tolist(), obs_median=float(np.median(dobs)),
                             reward=np.quantile(drew, [0.5, 0.99, 1.0]).tolist(), n=int(dq.size))
    print(f"ant one step: qpos max {dq.max():.3g} (median {np.median(dq):.3g}); obs median {np.median(dobs):.3g}; "
          f"reward median {np.median(drew):.3g}, 99% {np.quantile(drew, 0.99):.3g}, max {drew.max():.3g}")
    assert dq.size > 2000  # the ant stays up: most of the 48 x 100 steps are compared
    assert np.quantile(dq, 0.99) < ANT_ONE_STEP["qpos_q99"] and dq.max() < ANT_ONE_STEP["qpos_max"]
    assert np.median(dobs) < ANT_ONE_STEP["obs_median"]
    assert np.median(drew) < ANT_ONE_STEP["reward_median"]
    assert np.quantile(drew, 0.99) < ANT_ONE_STEP["reward_q99"]
    # and the first step from identical reset states, free-running
    _, _, _, _, _, m, nat = ant_runs
    assert np.median(np.abs(nat["reward"][0] - m["reward"][0])) < ANT_ONE_STEP["reward_median"]


ONE_STEP_MEASURED: dict = {}


def episode_alive(done):
    return np.cumprod(np.concatenate([np.ones((1, done.shape[1])), 1.0 - done[:-1]]), axis=0)


def test_ant_returns_agree_statistically(ant_runs):
    """Paired returns of the same linear policy from the same starts: mean difference within 3 SE."""
    _, _, _, _, _, m, nat = ant_runs
    rm, rn = episode_returns(m["reward"], m["done"]), episode_returns(nat["reward"], nat["done"])
    d = rm - rn
    se = d.std(ddof=1) / np.sqrt(d.size)
    print(f"ant returns over {HORIZON} steps: mjx {rm.mean():.2f}, native {rn.mean():.2f}, paired diff "
          f"{d.mean():.3f} +- {se:.3f}")
    assert abs(d.mean()) < 3 * se + 1e-9
    # the same comparison unpaired, with each engine's own spread
    se2 = np.sqrt(rm.var(ddof=1) / rm.size + rn.var(ddof=1) / rn.size)
    assert abs(rm.mean() - rn.mean()) < 3 * se2


def test_hopper_agrees_step_by_step(hopper_runs):
    _, _, _, _, _, m, nat = hopper_runs
    alive = episode_alive(np.maximum(m["done"], nat["done"]))[..., None]
    dq = np.abs(nat["q"] - m["q"]) * alive
    dobs = np.abs(nat["obs"] - m["obs"]) * alive
    drew = np.abs(nat["reward"] - m["reward"]) * alive[..., 0]
    print(f"hopper free run over {HORIZON} steps: qpos max {dq.max():.3g}, obs max {dobs.max():.3g}, "
          f"reward max {drew.max():.3g}")
    assert dq.max() < HOPPER_FREE_RUN["qpos_max"]
    assert dobs.max() < HOPPER_FREE_RUN["obs_max"]
    assert drew.max() < HOPPER_FREE_RUN["reward_max"]
    np.testing.assert_array_equal(m["done"] * alive[..., 0], nat["done"] * alive[..., 0])
    rm, rn = episode_returns(m["reward"], m["done"]), episode_returns(nat["reward"], nat["done"])
    np.testing.assert_allclose(rm, rn, atol=1e-2)


CONVERGED = (("solver", "mjSOL_NEWTON"), ("disableflags", "mjDSBL_EULERDAMP"), ("iterations", 100),
             ("ls_iterations", 50))


def converged_check(n=4, horizon=10) -> dict:
    """Run in a process with JAX_ENABLE_X64=1: largest engine differences with a converged solver."""
    from bench_mujoco.tasks import get_task

    task = get_task("ant")
    q0, qd0 = starts("ant", n, seed=5)
    W, b = linear_policy(task, seed=6)
    m = run_mjx("ant", q0, qd0, W, b, horizon, options=CONVERGED, x64=True)
    nat = run_native("ant", q0, qd0, W, b, horizon, options=CONVERGED)
    return {"dtype": str(m["q"].dtype), "qpos": float(np.abs(m["q"] - nat["q"]).max()),
            "reward": float(np.abs(m["reward"] - nat["reward"]).max()),
            "done_equal": bool((m["done"] == nat["done"]).all())}


def test_ant_converged_solver_agrees_exactly():
    """With a converged solver and float64 the same task code on both engines agrees to ~1e-9: the Ant gap
    above is the solver options brax uses for MJX, not a difference in model, reward or bookkeeping.
    (A subprocess, because 64-bit JAX is a process-wide switch.)"""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys, json; sys.path.insert(0, sys.argv[1]); import test_bench_parity as t; "
            "print('RESULT ' + json.dumps(t.converged_check()))")
    env = {**os.environ, "JAX_ENABLE_X64": "1", "JAX_PLATFORMS": "cpu"}
    r = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], env=env, capture_output=True,
                       text=True, timeout=600)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and lines, r.stderr[-3000:]
    res = json.loads(lines[-1][7:])
    print(f"ant, converged solver, float64: {res}")
    assert res["dtype"] == "float64"
    assert res["qpos"] < 1e-7 and res["reward"] < 1e-6 and res["done_equal"]


def _shipped_experts():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "bench_mujoco" / "experts"
    return sorted(p for p in root.glob("*/policy.safetensors")) if root.is_dir() else []


@pytest.mark.parametrize("path", _shipped_experts() or [None], ids=lambda p: p.parent.name if p else "none")
def test_shipped_expert_returns_agree_across_engines(path):
    """A shipped expert's mean return on its own task agrees across engines within standard errors:
    16 full episodes of the deterministic policy from the same start states on both engines."""
    if path is None:
        pytest.skip("no expert checkpoint shipped in bench_mujoco/experts/")
    import jax

    from bench_mujoco import checkpoint as ckpt, numpy_policies as npol
    from bench_mujoco.evaluate import jax_policy
    from bench_mujoco.mjx_env import make_env, rollout
    from bench_mujoco.native import NativeEngine, run_episodes

    params, config, man = ckpt.load_checkpoint(path.parent)
    task = man["task"]["name"]
    n = 16
    q0, qd0 = starts(task, n, seed=7)
    with NativeEngine(task) as eng:
        nat = run_episodes(eng, npol.NumpyPolicy(params, config, deterministic=True), n,
                           np.random.default_rng(0), start=(q0, qd0))
    m = rollout(make_env(task), jax_policy(params, config, deterministic=True), jax.random.PRNGKey(0), n,
                start=(q0.astype(np.float32), qd0.astype(np.float32)))
    d = m["return"] - nat["return"]
    se_paired = d.std(ddof=1) / np.sqrt(n)
    se = np.sqrt(m["return"].var(ddof=1) / n + nat["return"].var(ddof=1) / n)
    print(f"{path.parent.name} on {task}: mjx {m['return'].mean():.1f} +- {m['return'].std(ddof=1) / 4:.1f}, "
          f"native {nat['return'].mean():.1f} +- {nat['return'].std(ddof=1) / 4:.1f}; paired diff "
          f"{d.mean():.1f} +- {se_paired:.1f}")
    assert abs(m["return"].mean() - nat["return"].mean()) < 3 * se + 1e-6
