# Table 5 of the thesis (appendix H.3): Hopper, learned from scratch. Randomly initialised agents
# (the observation normaliser set from the dataset), 5120 rows of two 1000-step trajectories from the
# expert and the bad agent, three settings. Hyper-parameters: each objective's defaults except SimPO's
# gamma (the thesis: 10); the thesis tuned the rest per setting without listing them.
kind: mujoco
name: hopper_table5
description: Table 5, Hopper from random initialisation (paper scale)
task: hopper
agents:
  good: hopper_expert
  bad: hopper_bad
dataset:
  rows: 5120
  trajectory_length: 1000
  judge_temperature: 10.0
settings:
  - {name: base, kind: base}
  - {name: mixed, kind: mixed}
  - {name: noisy-0.1, kind: noisy, flip: 0.1}
objectives:
  - {label: DPO, name: dpo, params: {beta: 0.1}}
  - {label: IPO, name: ipo, params: {tau: 0.1}}
  - {label: CPO, name: cpo, params: {beta: 0.1, alpha: 1.0}}
  - {label: ORPO, name: orpo, params: {lam: 0.1, squash_density: true}}
  - {label: SimPO, name: simpo, params: {beta: 2.0, gamma: 10.0}}   # the thesis: gamma = 10 (lower limited it)
training:
  epochs: 12              # Table 6
  sft_epochs: 10          # DPO, IPO, SimPO, R-DPO (and KTO, f-DPO): 10 epochs SFT, then 2 of the objective
  minibatch_size: 2
  learning_rate: 1.0e-3
  max_grad_norm: 1.3
  agents: 25              # agents per cell: mean +- standard error over 25 agents
  init: random   # learned from scratch
evaluation:
  episodes: 100
  engine: mujoco
  deterministic: false
output_dir: runs/bench/hopper_table5
seed: 0
