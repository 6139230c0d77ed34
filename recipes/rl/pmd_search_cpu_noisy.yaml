# pmd_search_cpu.yaml with estimated Q: every iteration sees Qhat = Q + 0.3 U[-1, 1] per state and
# action (Theorem 2.2's estimation error; the thesis's GAE estimates stand behind it), so a larger
# step is no longer simply better and the learned map is compared with each baseline at its best step
# size. Held-out random configurations only (no named ones). About 4 minutes on 2 cores.
base: pmd_search_cpu.yaml
name: pmd_search_cpu_noisy
description: a mirror map for estimated-Q PMD learned on random 5 x 5 Grid-Worlds (CPU preset)
pmd:
  noise: 0.3
  named: []
  baseline_etas: [0.3, 1.0, 3.0, 10.0]
