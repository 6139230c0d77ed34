# The bench's quick start: seven objectives on the Three-Legged Ant in three dataset settings, about
# 10 minutes on a 2-core CPU. The same code path as the paper-scale recipes (tla_table1.yaml), at a
# smaller scale: 256 rows instead of 1280, 5 agents per cell instead of 25, 20 evaluation episodes per
# agent instead of 100.
#
# Learning rates: Table 6's 1e-3 for the one-stage objectives and every SFT stage. For the preference
# stage of the two-step objectives (DPO, IPO, SimPO) we use lower rates: at 1e-3 their two epochs undo
# what the SFT epochs learned (a sweep on the base setting, docs/bench.md), much as the thesis's LLM
# runs drop from 5e-5 (SFT) to 5e-7 (DPO, SimPO).
kind: mujoco
name: quickstart
description: TLA, 7 objectives x {base, mixed, noisy 0.3}, 256 rows, 5 agents per cell
task: tla
agents:
  good: tla_target        # the target agent (trained on TLA), shipped in bench_mujoco/experts/
  bad: ant_original       # the original agent (trained on Ant); every trained agent starts from it
dataset:
  rows: 256
  trajectory_length: 1000
  judge_temperature: 10.0
settings:
  - {name: base, kind: base}
  - {name: mixed, kind: mixed}
  - {name: noisy-0.3, kind: noisy, flip: 0.3}
objectives:
  - {label: SFT, name: sft}
  - label: DPO
    name: dpo
    params: {beta: 0.1}
    stages: [{objective: sft, epochs: 10}, {objective: self, epochs: 2, learning_rate: 1.0e-4}]
  - label: IPO
    name: ipo
    params: {tau: 1.0}
    stages: [{objective: sft, epochs: 10}, {objective: self, epochs: 2, learning_rate: 1.0e-4}]
  - {label: CPO, name: cpo, params: {beta: 0.1, alpha: 1.0}}
  - {label: ORPO, name: orpo, params: {lam: 0.1, squash_density: true}}
  - label: SimPO
    name: simpo
    params: {beta: 2.0, gamma: 1.0}
    stages: [{objective: sft, epochs: 10}, {objective: self, epochs: 2, learning_rate: 1.0e-5}]
  - {label: "TA-MPO (t^2)", name: ta_mpo, params: {beta: 1.0, schedule: quadratic}}
training:
  epochs: 12
  sft_epochs: 10
  minibatch_size: 2
  learning_rate: 1.0e-3
  max_grad_norm: 1.3
  agents: 5
  init: bad
evaluation:
  episodes: 20
  engine: mujoco
  deterministic: false
output_dir: runs/bench/quickstart
seed: 0
