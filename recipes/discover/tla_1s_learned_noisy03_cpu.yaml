# The CPU preset of Table 1's "1S-MPO, learned g (noisy 0.3)": 1S-MPO with g, psi and phi^-1 learned,
# started at ORPO, searched on TLA noisy-0.3.
# The same code path as the paper-scale searches, scaled down (docs/discovery.md, "The learned space on
# a CPU", sets each quantity beside Table 7's): 36 hidden units instead of 126, 16 members instead of
# 256, 20 generations instead of 256, 256 rows instead of 1280; Table 7's sigma 0.03 and 100
# episodes per member, with common random numbers for the whole search. The hidden units see squashed
# inputs and add in the input's units (hidden_input: squashed; mpo/learned.py says why). About 35 minutes
# alone on a 2-core CPU for the search, then the comparison.
#     mpo discover recipes/discover/tla_1s_learned_noisy03_cpu.yaml
base: _base/tla_cpu_search.yaml
name: tla-1s-learned-noisy03-cpu
description: "TLA noisy-0.3: 1S-MPO with learned g, psi, phi^-1 from ORPO (CPU preset)"
setting: {name: noisy-0.3, kind: noisy, flip: 0.3}
search:
  space: learned
  init: orpo
  learn: [g, psi, phi_inv]
  hidden: 36
  hidden_input: squashed  # at trajectory scale 'affine' leaves every hidden slope ~1e-4 of the skips'
  params: {lam: 0.1, squash_density: true}  # ORPO as the bench's row: densities above 1 stay in the odds
strategy: {name: open_es, population: 16, sigma: 0.03, sigma_decay: 0.99, learning_rate: 0.02}
generations: 20
output_dir: runs/discover/tla-1s-learned-noisy03-cpu
