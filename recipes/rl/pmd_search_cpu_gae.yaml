# Chapter 4's Grid-World search in the thesis's own setting, at CPU size: PMD by SGD on a softmax table
# with GAE-estimated Q, phi^-1 the 126-unit network (pmd_search_gridworld.yaml), on 5 x 5 grids of 2
# objects with 64 iterations of 32 environments x 32 steps and 8 epochs; Open-ES with 16 members for 20
# generations; evaluated on 16 held-out random configurations. About 20 minutes on 2 cores; docs/rl.md
# has the results.
base: pmd_search_gridworld.yaml
name: pmd_search_cpu_gae
description: a mirror map (phi^-1) for SGD PMD with GAE learned on random 5 x 5 Grid-Worlds (CPU preset)
pmd:
  train: {count: 64, first_seed: 0, shape: [5, 5], n_objects: 2, n_walls: 6}
  test: {count: 16, first_seed: 1000, shape: [5, 5], n_objects: 2, n_walls: 6}
  named: []
  iterations: 64
  sgd: {num_envs: 32, num_steps: 32, epochs: 8}
  # sigma 0.05: at 0.3 the 126 units, about 63 of them switched on by each perturbation, swamp a p + b log p
  # (a first try at 0.3: mean fitness 0.08 and 0.02 in generations 0 and 1; at 0.05: 0.7 to 2.3)
  strategy: {name: open_es, population: 16, sigma: 0.05, sigma_decay: 0.995, learning_rate: 0.05, shaping: pair_rank}
  generations: 20
  baseline_etas: [0.3, 1.0]
