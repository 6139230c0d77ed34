# Figure 1's runs on a 2-core CPU: the same rows, environments and settings as ampo_figure1.yaml,
# 32 seeds instead of 100 (about an hour on 2 cores; docs/rl.md has the results).
base: ampo_figure1.yaml
name: ampo_cpu
description: Figure 1 of chapter 3 at 32 seeds (CPU preset)
ampo:
  seeds: 32
