# The CPU preset of discovery: search the CPO family (alpha, beta) on TLA noisy-0.3, the setting with the
# thesis's largest margin, then retrain the answer with fresh seeds beside the quick start's baselines.
# About 60 minutes on a 2-core CPU (docs/discovery.md):
#     mpo discover recipes/discover/tla_noisy03_cpu.yaml
# The same code path as the paper-scale searches (tla_1s_learned_noisy03.yaml), smaller: the quick start's
# 256-row datasets (from its cache), 8 members (4 antithetic pairs) instead of 256, 20 episodes per member
# instead of 100, and a coefficient space instead of 126-unit networks. The thesis's own 1S search with
# g = log sigmoid converged to this family (MPO chapter, section 4.1): alpha log pi(tw) + lambda log
# sigmoid(beta (log pi(tw) - log pi(tl))), low alpha and high beta on noisy data. Both are searched in log
# space, so sigma 0.3 is a ~30% relative perturbation and Adam at 0.1 moves them ~10% per generation.
kind: discover
name: tla-noisy03-cpu
description: "TLA noisy-0.3: CPO's alpha and beta searched by Open-ES (8 members, 20 generations)"
task: tla
agents: {good: tla_target, bad: ant_original}
dataset: {rows: 256, trajectory_length: 1000, judge_temperature: 10.0}
setting: {name: noisy-0.3, kind: noisy, flip: 0.3}
search:
  space: coefficients
  objective: {name: cpo, params: {alpha: 1.0, beta: 0.1}}
  coefficients: [alpha, beta]
strategy: {name: open_es, population: 8, sigma: 0.3, sigma_decay: 0.99, learning_rate: 0.1}
generations: 20
training: {epochs: 12, sft_epochs: 10, minibatch_size: 2, learning_rate: 1.0e-3, max_grad_norm: 1.3, init: bad}
fitness: {episodes: 20, engine: mujoco, deterministic: false, episode_length: 1000}
comparison:
  settings:
    - {name: base, kind: base}
    - {name: mixed, kind: mixed}
    - {name: noisy-0.3, kind: noisy, flip: 0.3}
  # The quick start's rows and hyper-parameters (their tuning budget: docs/bench.md's learning-rate sweep),
  # plus TA-MPO at the thesis's beta 0.05 beside the quick start's 1.0 (the noisy-0.3 collapse question).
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
    - {label: "TA-MPO (t^2, beta 0.05)", name: ta_mpo, params: {beta: 0.05, schedule: quadratic}}
  agents: 8
  episodes: 20
  seed: 1
output_dir: runs/discover/tla-noisy03-cpu
seed: 0
