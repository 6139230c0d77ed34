# Chapter 4's Grid-World search at the thesis's ES scale (Tables 2 and 4, L11544-11590): OpenAI-ES with
# a population of 512 for 512 generations, sigma 0.5 decaying by 0.995, learning rate 0.01 and the
# per-pair rank transform; PMD as section 4.1 runs it: a softmax table trained by SGD (learning rate
# 40, 32 epochs of one minibatch) on 64 environments x 32 steps per iteration with GAE, 128 iterations
# at eta 0.1, gamma 0.99, phi^-1 the 126-unit network (L10478-10482). GPU-scale work; the CPU presets
# are pmd_search_cpu_gae.yaml (this code, smaller) and pmd_search_cpu.yaml (exact Q).
#   mpo rl recipes/rl/pmd_search_gridworld.yaml
kind: rl
name: pmd_search_gridworld
method: pmd_search
description: a mirror map for exact-Q PMD learned on random Grid-Worlds (thesis ES scale)
seed: 0
pmd:
  train: {count: 256, first_seed: 0, shape: [6, 6], n_objects: 3, n_walls: 6}
  test: {count: 256, first_seed: 100000, shape: [6, 6], n_objects: 3, n_walls: 6}
  named: [dense, sparse, long, longer, long_dense]
  gamma: 0.99
  iterations: 128
  eta: 0.1
  estimator: gae        # sgd: SGDPMDConfig defaults, Table 2: 64 x 32 steps, 32 epochs of 1 minibatch, SGD 40
  hidden: 126
  init: negentropy
  strategy: {name: open_es, population: 512, sigma: 0.5, sigma_decay: 0.995, learning_rate: 0.01, shaping: pair_rank}
  generations: 512
  baselines: [negentropy, l2]
  baseline_etas: [0.3, 1.0, 3.0]
