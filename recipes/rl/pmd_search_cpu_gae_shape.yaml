# The CPU preset in the thesis's setting (pmd_search_cpu_gae.yaml) with phi^-1's scale fixed: every
# member's map is scaled to rise by ln 1000 = 6.908 from p = 0.001 to 1, the negative entropy's rise, so
# the search learns the map's shape and cannot shrink the proximal term away (the free-scale search
# ended at a constant phi^-1, a step size; docs/rl.md). About 18 minutes on 2 cores.
base: pmd_search_cpu_gae.yaml
name: pmd_search_cpu_gae_shape
description: the shape of phi^-1 for SGD PMD with GAE learned on random 5 x 5 Grid-Worlds at a fixed scale (CPU preset)
pmd:
  rise: 6.907755
