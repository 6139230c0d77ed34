# Chapter 4's AMPO map search on a 2-core CPU: the code and inner-run settings of ampo_search_bcs.yaml
# with a smaller strategy (population 8, 10 generations, inner runs of 2.5e5 steps) and 8 evaluation
# seeds at the full 5e5 steps, l2 added as a baseline. About 45 minutes on 2 cores; docs/rl.md has
# the results.
base: ampo_search_bcs.yaml
name: ampo_search_cpu
description: Table 1 of chapter 4 on CartPole-v1 and Acrobot-v1 (CPU preset)
ampo:
  seeds: 8
  rows:
    - {name: negentropy, eta: 0.9}
    - {name: l2, mirror_map: l2, eta: 0.9}
search:
  strategy: {name: sep_cma_es, population: 8, sigma: 0.5}
  generations: 10
  settings: {total_timesteps: 250000}
