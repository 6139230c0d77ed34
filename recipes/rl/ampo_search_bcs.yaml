# Chapter 4's AMPO map search at the thesis's scale (Tables 3 and 4, L11568-11590): sep-CMA-ES with a
# population of 128 for 600 generations on each basic-control environment, inner runs of 5e5 steps,
# then every learned map and the negative entropy evaluated on every environment (Table 1's BCS
# columns, 100 runs). GPU work: one generation is 6.4e7 environment steps (the thesis: 8 GTX 1080Ti,
# about 48 hours per environment). The CPU preset is ampo_search_cpu.yaml.
#   mpo rl recipes/rl/ampo_search_bcs.yaml
kind: rl
name: ampo_search_bcs
method: ampo_search
description: Table 1 of chapter 4 on CartPole-v1 and Acrobot-v1 (thesis scale)
seed: 0
ampo:
  envs: [CartPole-v1, Acrobot-v1]
  seeds: 100
  # Table 3, BCS: 5e5 steps, 4 environments x 128 steps, 4 minibatches, 16 epochs, Adam 4e-3,
  # gradient norm 1.4, gamma 0.99 (the rest: AMPOConfig's defaults)
  settings: {total_timesteps: 500000, num_envs: 4, num_steps: 128, num_minibatches: 4, update_epochs: 16,
             learning_rate: 4.0e-3, max_grad_norm: 1.4, gamma: 0.99}
  rows:
    - {name: negentropy, eta: 0.9}
search:
  envs: [CartPole-v1, Acrobot-v1]
  pieces: 16
  eta: 0.9
  strategy: {name: sep_cma_es, population: 128, sigma: 2.0}
  generations: 600
