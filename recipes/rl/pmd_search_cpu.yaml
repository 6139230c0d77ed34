# Chapter 4's Grid-World search on a 2-core CPU with exact Q: tabular PMD with Q = r + gamma P V solved
# exactly (phi learned, 12 units) on 5 x 5 grids of 2 objects (100 states), 64 PMD iterations, Open-ES
# with 32 members for 30 generations; evaluated on 16 held-out random configurations and Oh et al.'s
# five named ones. About 15 minutes on 2 cores; docs/rl.md has the results. The thesis's own setting
# (GAE and SGD, phi^-1 learned) at CPU size is pmd_search_cpu_gae.yaml.
base: pmd_search_gridworld.yaml
name: pmd_search_cpu
description: a mirror map for exact-Q PMD learned on random 5 x 5 Grid-Worlds (CPU preset)
pmd:
  estimator: exact
  hidden: 12
  train: {count: 64, first_seed: 0, shape: [5, 5], n_objects: 2, n_walls: 6}
  test: {count: 16, first_seed: 1000, shape: [5, 5], n_objects: 2, n_walls: 6}
  iterations: 64
  strategy: {name: open_es, population: 32, sigma: 0.3, sigma_decay: 0.995, learning_rate: 0.05, shaping: pair_rank}
  generations: 30
