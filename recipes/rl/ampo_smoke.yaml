# AMPO and PPO on CartPole for a few updates, two seeds (CI's smoke test; the same code as
# ampo_figure1.yaml):  mpo rl recipes/rl/ampo_smoke.yaml
kind: rl
name: ampo_smoke
method: ampo
description: AMPO (negentropy, l2, Tsallis 1.5) and PPO, a few updates on CartPole-v1
seed: 0
ampo:
  envs: [CartPole-v1]
  seeds: 2
  settings: {total_timesteps: 2560, num_envs: 4, num_steps: 64, update_epochs: 2, num_minibatches: 2}
  rows:
    - {name: negentropy}
    - {name: l2, mirror_map: l2}
    - {name: tsallis-1.5, mirror_map: {name: tsallis, q: 1.5}}
    - {name: ppo, loss: ppo, settings: {learning_rate: 2.5e-4}}
