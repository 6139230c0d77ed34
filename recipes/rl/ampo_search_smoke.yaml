# A map search in seconds (CI's smoke test; the same code as ampo_search_bcs.yaml): two generations
# of sep-CMA-ES over phi_psi on CartPole, then the found map beside the negative entropy.
#   mpo rl recipes/rl/ampo_search_smoke.yaml
kind: rl
name: ampo_search_smoke
method: ampo_search
description: sep-CMA-ES over the piecewise-linear map, two tiny generations on CartPole-v1
seed: 0
ampo:
  envs: [CartPole-v1]
  seeds: 2
  settings: {total_timesteps: 2048, num_envs: 4, num_steps: 64, update_epochs: 2, num_minibatches: 2}
  rows:
    - {name: negentropy, eta: 0.9}
search:
  envs: [CartPole-v1]
  pieces: 4
  strategy: {name: sep_cma_es, population: 4, sigma: 0.5}
  generations: 2
