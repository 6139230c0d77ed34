# Table 1 of the thesis (MPO chapter, section 4.2): the Three-Legged Ant, four dataset settings, the
# human-designed objectives and TA-MPO. Paper scale (shared with Table 4: _base/tla_paper.yaml).
# Cost on a 2-core CPU: several hours (docs/bench.md); the quick start (quickstart.yaml) is the same
# code path at a smaller scale.
kind: mujoco
base: _base/tla_paper.yaml
name: tla_table1
description: Table 1, Three-Legged Ant (paper scale)
settings:
  - {name: base, kind: base}
  - {name: mixed, kind: mixed}
  - {name: noisy-0.1, kind: noisy, flip: 0.1}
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
  - {label: "TA-MPO (t^2)", name: ta_mpo, params: {beta: 0.1, schedule: quadratic}}
output_dir: runs/bench/tla_table1
