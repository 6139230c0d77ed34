# Table 1's "2S-MPO, learned g (mixed)" row: 2S-MPO (eq. 10) started at DPO with g and phi^-1 learned,
# after 10 SFT epochs (the SFT stage does not depend on the candidate: it trains once per generation).
#     mpo discover recipes/discover/tla_2s_learned_mixed.yaml
kind: discover
base: _base/tla_paper_search.yaml
name: tla-2s-learned-mixed
description: "TLA mixed: 2S-MPO with learned g and phi^-1 after SFT (Table 7's Open-ES)"
setting: {name: mixed, kind: mixed}
search:
  space: learned
  init: dpo
  learn: [g, phi_inv]
  hidden: 126
  hidden_input: squashed  # at trajectory scale 'affine' leaves every hidden slope ~1e-4 of the skips' (mpo/learned.py)
  params: {beta: 0.1}
output_dir: runs/discover/tla-2s-learned-mixed
