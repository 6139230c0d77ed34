# Chapter 4's Grid-World search in the thesis's own setting, at CPU size: PMD by SGD on a softmax table
# with GAE-estimated Q (Table 2's 32 epochs of SGD at learning rate 40, eta 0.1), on 5 x 5 grids of 2
# objects with 64 iterations of 32 environments x 32 steps; phi^-1 the thesis's network with 6 hidden
# units (one per activation) instead of 126; Open-ES with 32 members for 30 generations; evaluated on 16
# held-out random configurations beside the baselines at four step sizes. About 18 minutes on 2 cores;
# docs/rl.md has the results.
base: pmd_search_gridworld.yaml
name: pmd_search_cpu_gae
description: a mirror map (phi^-1) for SGD PMD with GAE learned on random 5 x 5 Grid-Worlds (CPU preset)
pmd:
  train: {count: 64, first_seed: 0, shape: [5, 5], n_objects: 2, n_walls: 6}
  test: {count: 16, first_seed: 1000, shape: [5, 5], n_objects: 2, n_walls: 6}
  named: []
  iterations: 64
  sgd: {num_envs: 32, num_steps: 32, epochs: 32}
  # 6 units, not 126: with 16 antithetic pairs a generation, the 380 coordinates of the 126-unit network
  # drifted by Adam's step whatever the signal, and the map got worse than its start (docs/rl.md)
  hidden: 6
  # sigma 0.05: at 0.3 the hidden units switched on by each perturbation swamp a p + b log p
  strategy: {name: open_es, population: 32, sigma: 0.05, sigma_decay: 0.995, learning_rate: 0.05, shaping: pair_rank}
  generations: 30
  baseline_etas: [0.3, 1.0, 3.0]
