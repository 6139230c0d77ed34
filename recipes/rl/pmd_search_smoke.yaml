# A Grid-World map search in seconds (CI's smoke test; the same code as pmd_search_gridworld.yaml).
#   mpo rl recipes/rl/pmd_search_smoke.yaml
kind: rl
name: pmd_search_smoke
method: pmd_search
description: Open-ES over phi_theta for exact-Q PMD, two tiny generations on 3 x 3 Grid-Worlds
seed: 0
pmd:
  estimator: exact
  train: {count: 4, first_seed: 0, shape: [3, 3], n_objects: 1, n_walls: 1}
  test: {count: 3, first_seed: 100, shape: [3, 3], n_objects: 1, n_walls: 1}
  iterations: 8
  hidden: 3
  strategy: {name: open_es, population: 4, sigma: 0.3, sigma_decay: 0.995, learning_rate: 0.05, shaping: pair_rank}
  generations: 2
  baseline_etas: [1.0]
