"""Environment steps per second of the AMPO loop (``mpo.rl.ampo.make_train``) against plain gymnax
stepping, measured side by side in one run.

Every variant runs the same environments (gymnax's, with the ``LogWrapper`` and five-value step AMPO
uses), the same number of parallel environments, unroll length, updates and seeds, vmapped over the
seeds and jitted whole; each is called once to compile and once timed. The variants:

- ``gymnax, random actions``: ``lax.scan`` over ``env.step`` with uniformly drawn actions, nothing else;
- ``AMPO <map>, E epochs``: the whole training loop (rollout with the policy network and the Bregman
  projection, GAE, E epochs of minibatch regression), for several maps (negentropy: softmax; l2:
  sort-based projection; piecewise_linear and tsallis: bisection);
- ``PPO, E epochs``: the same loop with PPO's loss.

    python benchmarks/ampo_throughput.py [--env CartPole-v1] [--seeds 8] [--updates 100]

Defaults: chapter 4's basic-control settings (Table 3: 4 environments x 128 steps, 4 minibatches, 16
epochs). Prints one table: seconds, env steps per second (all seeds counted) and the ratio to plain
stepping. Ratios measured in one run are what to compare across machines, not the absolute rates.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def timed(fn, *args):
    import jax

    jax.block_until_ready(fn(*args))  # compile
    t = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t


def plain_stepping(env_name: str, num_envs: int, steps: int):
    """``run(keys) -> rewards``: gymnax stepping alone, random actions, vmapped over seeds."""
    import jax

    from mpo.rl.ampo import make_env

    env, params = make_env(env_name)
    n_actions = env.action_space(params).n

    def one(key):
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, num_envs), params)

        def step(c, _):
            state, key = c
            key, k_act, k_step = jax.random.split(key, 3)
            action = jax.random.randint(k_act, (num_envs,), 0, n_actions)
            _, state, reward, _, _ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                jax.random.split(k_step, num_envs), state, action, params)
            return (state, key), reward.sum()

        return jax.lax.scan(step, (state, key), None, steps)[1].sum()

    return jax.jit(jax.vmap(one))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="CartPole-v1")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--updates", type=int, default=100)
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--num-steps", type=int, default=128)
    args = ap.parse_args(argv)

    import jax

    from mpo.rl.ampo import AMPOConfig, make_train

    keys = jax.random.split(jax.random.key(0), args.seeds)
    steps_per_seed = args.updates * args.num_envs * args.num_steps
    total = steps_per_seed * args.seeds
    base = dict(env=args.env, total_timesteps=steps_per_seed, num_envs=args.num_envs, num_steps=args.num_steps,
                num_minibatches=4, learning_rate=4e-3, max_grad_norm=1.4, eta=0.9)
    variants = [("gymnax, random actions", None)]
    for epochs in (16, 1):
        variants.append((f"AMPO negentropy, {epochs} epochs", AMPOConfig(**base, update_epochs=epochs)))
    for mm, label in (("l2", "l2"), ({"name": "tsallis", "q": 1.5}, "tsallis 1.5"),
                      ({"name": "piecewise_linear", "pieces": 16}, "piecewise_linear 16")):
        variants.append((f"AMPO {label}, 16 epochs", AMPOConfig(**base, update_epochs=16, mirror_map=mm)))
    variants.append(("PPO, 16 epochs", AMPOConfig(**{**base, "eta": 1.0}, update_epochs=16, loss="ppo")))

    print(f"{args.env}: {args.seeds} seeds x {args.num_envs} envs x {args.num_steps} steps x {args.updates} updates "
          f"= {total} env steps per variant; {platform.processor() or platform.machine()}, "
          f"{jax.device_count()} {jax.default_backend()} device(s)")
    print("| variant | seconds | env steps/s | ratio to plain stepping |\n|---|---:|---:|---:|")
    plain = None
    for name, cfg in variants:
        fn = plain_stepping(args.env, args.num_envs, steps_per_seed // args.num_envs) if cfg is None \
            else jax.jit(jax.vmap(make_train(cfg)))
        secs = timed(fn, keys)
        rate = total / secs
        plain = plain or rate
        print(f"| {name} | {secs:.2f} | {rate:,.0f} | {rate / plain:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
