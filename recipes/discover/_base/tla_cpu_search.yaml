# What the CPU presets of the learned space share (docs/discovery.md, "The learned space on a CPU"): the
# quick start's 256-row TLA datasets (from its cache), Table 6's inner run, fitness with common random
# numbers across the whole search, and a comparison with fresh seeds against the quick start's rows plus
# LPO and SLiC-HF (Table 1 has both), 16 agents per cell on the three settings.
kind: discover
task: tla
agents: {good: tla_target, bad: ant_original}
dataset: {rows: 256, trajectory_length: 1000, judge_temperature: 10.0}
training: {epochs: 12, sft_epochs: 10, minibatch_size: 2, learning_rate: 1.0e-3, max_grad_norm: 1.3, init: bad}
fitness: {episodes: 100, agents: 1, common_seeds: true, engine: mujoco, deterministic: false, episode_length: 1000}
comparison:
  settings:
    - {name: base, kind: base}
    - {name: mixed, kind: mixed}
    - {name: noisy-0.3, kind: noisy, flip: 0.3}
  baselines:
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
    - {label: LPO, name: lpo, params: {lam: 1.0}}
    - {label: SLiC-HF, name: slic, params: {lam: 0.1, delta: 1.0}}
  agents: 16
  episodes: 50
  seed: 1
seed: 0
