# Table 1's "1S-MPO, g = log sigmoid (noisy 0.1)" row (3813 +- 47 against IPO's 3162 +- 66): psi and
# phi^-1 learned, g fixed at log sigmoid, started at ORPO.
#     mpo discover recipes/discover/tla_1s_logsigmoid_noisy01.yaml
kind: discover
base: _base/tla_paper_search.yaml
name: tla-1s-logsigmoid-noisy01
description: "TLA noisy-0.1: 1S-MPO with learned psi, phi^-1 and g = log sigmoid (Table 7's Open-ES)"
setting: {name: noisy-0.1, kind: noisy, flip: 0.1}
search:
  space: learned
  init: orpo
  learn: [psi, phi_inv]
  hidden: 126
  hidden_input: squashed  # at trajectory scale 'affine' leaves every hidden slope ~1e-4 of the skips' (mpo/learned.py)
  params: {lam: 0.1}
output_dir: runs/discover/tla-1s-logsigmoid-noisy01
