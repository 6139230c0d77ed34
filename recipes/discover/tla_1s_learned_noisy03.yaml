# Table 1's "1S-MPO, learned g (noisy 0.3)" row: the thesis's best on noisy-0.3 (3417 +- 82 against SFT's
# 2049 +- 33). 1S-MPO (eq. 11) with g, psi and phi^-1 all learned, 126 hidden units each, started at ORPO.
#     mpo discover recipes/discover/tla_1s_learned_noisy03.yaml
kind: discover
base: _base/tla_paper_search.yaml
name: tla-1s-learned-noisy03
description: "TLA noisy-0.3: 1S-MPO with learned g, psi, phi^-1 (Table 7's Open-ES)"
setting: {name: noisy-0.3, kind: noisy, flip: 0.3}
search:
  space: learned
  init: orpo
  learn: [g, psi, phi_inv]
  hidden: 126
  hidden_input: squashed  # at trajectory scale 'affine' leaves every hidden slope ~1e-4 of the skips' (mpo/learned.py)
  params: {lam: 0.1}
output_dir: runs/discover/tla-1s-learned-noisy03
