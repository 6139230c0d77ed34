# The bench's quick start: seven objectives on the Three-Legged Ant, base and noisy (0.3) data, about
# 10 minutes on a 2-core CPU. The same code path as the paper-scale recipes (tla_table1.yaml), smaller:
# 256 rows instead of 1280, 5 agents per cell instead of 25, 20 evaluation episodes instead of 100.
kind: mujoco
name: quickstart
description: TLA, 7 objectives x {base, noisy 0.3}, 256 rows, 5 agents per cell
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
  - {name: noisy-0.3, kind: noisy, flip: 0.3}
objectives:
  - {label: SFT, name: sft}
  - {label: DPO, name: dpo, params: {beta: 0.1}}
  - {label: IPO, name: ipo, params: {tau: 0.1}}
  - {label: CPO, name: cpo, params: {beta: 0.1, alpha: 1.0}}
  - {label: ORPO, name: orpo, params: {lam: 0.1, squash_density: true}}
  - {label: SimPO, name: simpo, params: {beta: 2.0, gamma: 1.0}}
  - {label: "TA-MPO (t^2)", name: ta_mpo, params: {beta: 0.1, schedule: quadratic}}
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
