"""The MuJoCo diagnostic bench: Three-Legged Ant and Hopper tasks, two engines, experts, datasets.

Modules (each imports its heavy stack only when used):

    tasks       the task definitions (model, observation, reward, termination, frame skip), ONCE
    native      engine ``mujoco``: native MuJoCo through ``mujoco.rollout`` (numpy, threads)
    mjx_env     engine ``mjx``: a brax ``PipelineEnv`` on the MJX backend (jit/vmap-able)
    policy      the brax-PPO-shaped policy network, numpy and JAX forms, safetensors checkpoints
    evaluate    returns of a policy on a task and engine (mean and standard error)
    experts     ``mpo bench experts``: brax PPO training with periodic checkpoints and a manifest
    cli         the ``mpo bench`` sub-commands (light at import time)

See docs/bench.md.
"""


def import_brax():
    """Import brax with the two lines mujoco.mjx prints on stdout dropped ("Failed to import warp: No
    module named 'warp'" and the same for mujoco_warp: NVIDIA Warp, an optional GPU backend the bench
    does not use, which a newcomer reads as an error). Anything else printed passes through. Call it
    before a function's first brax import."""
    import contextlib
    import io
    import sys

    if "brax" in sys.modules:
        return sys.modules["brax"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        import brax
    for line in buf.getvalue().splitlines(True):
        if not line.startswith(("Failed to import warp:", "Failed to import mujoco_warp:")):
            sys.stdout.write(line)
    return brax
