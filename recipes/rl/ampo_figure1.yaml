# Chapter 3's Figure 1: AMPO with five mirror maps against PPO on CartPole-v1 and Acrobot-v1
# (gymnax 1.0.1), at the settings of the thesis's public code (10 environments x 128 steps x 500
# updates = 640k steps, 10 epochs of 4 minibatches, Adam 1e-3 annealed, gradient norm 0.5, GAE
# lambda 0.95, gamma 0.99, constant step size eta 1) and 100 seeds, as the text says (the caption says
# 50). PPO: learning rate 2.5e-4, 4 epochs, 10 minibatches, entropy 0.01, clip 0.2.
# GPU work, or about 3 hours on 2 cores (100 seeds x 12 runs, 6-28 min each; a rerun resumes at the first missing
# (environment, row)); the CPU preset is ampo_cpu.yaml. docs/rl.md has the results.
kind: rl
name: ampo_figure1
method: ampo
description: Figure 1 of chapter 3, AMPO (e^x, sinh, x, Tsallis 0.5 and 1.5) against PPO, 100 seeds
seed: 0
ampo:
  envs: [CartPole-v1, Acrobot-v1]
  seeds: 100
  settings:
    total_timesteps: 640000
    num_envs: 10
    num_steps: 128
    update_epochs: 10
    num_minibatches: 4
    learning_rate: 1.0e-3
    anneal_lr: true
    max_grad_norm: 0.5
    gamma: 0.99
    gae_lambda: 0.95
    vf_coef: 0.5
  rows:
    - {name: negentropy, mirror_map: negentropy}
    - {name: sinh, mirror_map: sinh}
    - {name: l2, mirror_map: l2}
    - {name: tsallis-0.5, mirror_map: {name: tsallis, q: 0.5}}
    - {name: tsallis-1.5, mirror_map: {name: tsallis, q: 1.5}}
    - {name: ppo, loss: ppo, settings: {learning_rate: 2.5e-4, update_epochs: 4, num_minibatches: 10, ent_coef: 0.01, clip_eps: 0.2}}
  final_fraction: 0.1
