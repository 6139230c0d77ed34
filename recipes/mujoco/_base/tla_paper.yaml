# The paper-scale Three-Legged Ant settings that Tables 1 and 4 share (tla_table1.yaml, tla_table4.yaml
# name this file as base:). 1280 rows of two 1000-step trajectories, 25 agents per cell, 100 evaluation
# episodes per agent, Table 6's training settings. The thesis tuned every objective's hyper-parameters
# per setting and does not list them; the tables' values are each objective's defaults, not a search
# (per-setting values go in setting_params).
kind: mujoco
task: tla
agents:
  good: tla_target
  bad: ant_original
dataset:
  rows: 1280
  trajectory_length: 1000
  judge_temperature: 10.0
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
seed: 0
