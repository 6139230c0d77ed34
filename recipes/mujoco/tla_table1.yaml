# Table 1 of the thesis (MPO chapter, section 4.2): the Three-Legged Ant, four dataset settings, the
# human-designed objectives and TA-MPO. Paper scale: 1280 rows of two 1000-step trajectories, 25 agents
# per cell, 100 evaluation episodes per agent. The thesis tuned every objective's hyper-parameters per
# setting and does not list them; the values here are each objective's defaults, not a search
# (per-setting values go in setting_params). Cost on a 2-core CPU: several hours (docs/bench.md);
# the quick start (quickstart.yaml) is the same code path at a smaller scale.
kind: mujoco
name: tla_table1
description: Table 1, Three-Legged Ant (paper scale)
task: tla
agents:
  good: tla_target
  bad: ant_original
dataset:
  rows: 1280
  trajectory_length: 1000
  judge_temperature: 10.0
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
training:
  epochs: 12              # Table 6
  sft_epochs: 10          # DPO, IPO, SimPO, R-DPO (and KTO, f-DPO): 10 epochs SFT, then 2 of the objective
  minibatch_size: 2
  learning_rate: 1.0e-3
  max_grad_norm: 1.3
  agents: 25              # agents per cell: mean +- standard error over 25 agents
  init: bad      # every agent starts from the original agent
evaluation:
  episodes: 100
  engine: mujoco
  deterministic: false
output_dir: runs/bench/tla_table1
seed: 0
