# Table 4 of the thesis (appendix H.1): as Table 1 (tla_table1.yaml) with the mixed-quality setting
# replaced by noise 0.2, and KTO and f-DPO (Jensen-Shannon) added. Paper scale (shared with Table 1:
# _base/tla_paper.yaml).
kind: mujoco
base: _base/tla_paper.yaml
name: tla_table4
description: Table 4, Three-Legged Ant (paper scale)
settings:
  - {name: base, kind: base}
  - {name: noisy-0.1, kind: noisy, flip: 0.1}
  - {name: noisy-0.2, kind: noisy, flip: 0.2}
  - {name: noisy-0.3, kind: noisy, flip: 0.3}
objectives:
  - {label: RRHF, name: rrhf, params: {lam: 1.0}}
  - {label: SLiC-HF, name: slic, params: {lam: 0.1, delta: 1.0}}
  - {label: DPO, name: dpo, params: {beta: 0.1}}
  - {label: IPO, name: ipo, params: {tau: 0.1}}
  - {label: CPO, name: cpo, params: {beta: 0.1, alpha: 1.0}}
  - {label: ORPO, name: orpo, params: {lam: 0.1, squash_density: true}}
  - {label: R-DPO, name: rdpo, params: {beta: 0.1, alpha: -0.01}}
  - {label: SimPO, name: simpo, params: {beta: 2.0, gamma: 1.0}}
  - {label: SFT, name: sft}
  - {label: LPO, name: lpo, params: {lam: 1.0}}
  - {label: KTO, name: kto, params: {beta: 0.1}}
  - {label: f-DPO (Jensen-Shannon), name: fdpo, params: {beta: 0.1, divergence: js}}
  - {label: "TA-MPO (t^2)", name: ta_mpo, params: {beta: 0.1, schedule: quadratic}}
output_dir: runs/bench/tla_table4
