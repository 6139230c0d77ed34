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
