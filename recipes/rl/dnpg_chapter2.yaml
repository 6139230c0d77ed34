# Chapter 2's claims on a networked MDP, measured (docs/rl.md):
#   mpo rl recipes/rl/dnpg_chapter2.yaml                        -> runs/rl/dnpg_chapter2/ (table.md, *.png)
#   mpo rl recipes/rl/dnpg_chapter2.yaml network.kappa=0.3 output_dir=runs/rl/kappa03
#   mpo rl recipes/rl/dnpg_chapter2.yaml checks.scaling=null    (only the exact checks, a few minutes)
# Exact checks on a ring of 8 agents (2 states, 2 actions each: 65,536 global state-action pairs, solved
# by enumeration); the scaling check times Algorithm 1 with the sampler on rings of 4 to 2048 agents.
# About 11 minutes on a 2-core CPU, most of it the sampled runs.
kind: rl
name: dnpg_chapter2
method: dnpg
description: decentralized NPG on a ring of 8 agents (exact) and rings of 4..2048 (sampled)
seed: 0
network:
  graph: ring
  agents: 8
  n_states: 2
  n_actions: 2
  kappa: 0.1            # coupling: each agent's kernel reads its neighbours' states with weight kappa
  gamma: 0.9
  concentration: 5.0    # Dirichlet rows of the random kernels: rho(0) = 0.45 < 1/gamma (Assumption 4.1)
algorithm:
  eta: 1.0
  w_radius: 10.0        # W of (10)
  samples: 20000        # Algorithm 2 draws per iteration (sampled runs of the gap check)
  sgd_step: null        # Corollary 5.2's step
  alphas: null          # Appendix B's alpha_r: all 1
checks:
  independence: {agents: 4, iterations: 20}
  decay: {radii: [0, 1, 2, 3, 4], policy_radius: 1, iterations: 50}
  gap: {radii: [0, 1, 2, 3], iterations: 300, sampled_iterations: 15}
  scaling:
    agents: [4, 16, 64, 256, 1024, 2048]
    radius: 1
    iterations: 3
    samples: 1000
    exact_agents: [2, 4, 6, 8]
    centralized_agents: [2, 4, 8, 16]
    max_seconds: 300
