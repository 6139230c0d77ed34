# A seconds-long run of every dnpg check (CI's smoke test; the same code as dnpg_chapter2.yaml):
#   mpo rl recipes/rl/dnpg_smoke.yaml
kind: rl
name: dnpg_smoke
method: dnpg
description: every chapter-2 check on a ring of 4 agents, a few iterations each
seed: 0
network: {graph: ring, agents: 4, kappa: 0.1, gamma: 0.9, concentration: 5.0}
algorithm: {eta: 1.0, w_radius: 10.0, samples: 256}
checks:
  independence: {agents: 3, iterations: 3}
  decay: {radii: [0, 1, 2], policy_radius: 1, iterations: 3}
  gap: {radii: [0, 1], iterations: 5, sampled_iterations: 2}
  scaling: {agents: [4, 8], radius: 1, iterations: 2, samples: 64, exact_agents: [2, 4], centralized_agents: [4], max_seconds: 60}
