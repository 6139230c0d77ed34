# Table 7's Hopper search: 128 generations of Open-ES with 256 members, Hopper's 5120-row datasets from
# random initialisation (Table 5's setting). The thesis reports no discovered Hopper objective; this
# recipe runs the search it configured. 1S-MPO with learned g, psi, phi^-1, started at ORPO.
#     mpo discover recipes/discover/hopper_1s_learned_mixed.yaml
kind: discover
name: hopper-1s-learned-mixed
description: "Hopper mixed: 1S-MPO with learned g, psi, phi^-1 (Table 7's Hopper settings)"
task: hopper
agents: {good: hopper_expert, bad: hopper_bad}
dataset: {rows: 5120, trajectory_length: 1000, judge_temperature: 10.0}
setting: {name: mixed, kind: mixed}
search:
  space: learned
  init: orpo
  learn: [g, psi, phi_inv]
  hidden: 126
  hidden_input: squashed  # at trajectory scale 'affine' leaves every hidden slope ~1e-4 of the skips' (mpo/learned.py)
  params: {lam: 0.1}
strategy: {name: open_es, population: 256, sigma: 0.03, sigma_decay: 0.999, learning_rate: 0.02}
generations: 128
training: {epochs: 12, sft_epochs: 10, minibatch_size: 2, learning_rate: 1.0e-3, max_grad_norm: 1.3, init: random}
fitness: {episodes: 100, engine: mujoco, deterministic: false, episode_length: 1000}
comparison:
  settings:
    - {name: base, kind: base}
    - {name: mixed, kind: mixed}
    - {name: noisy-0.1, kind: noisy, flip: 0.1}
  baselines:
    - {label: DPO, name: dpo, params: {beta: 0.1}}
    - {label: IPO, name: ipo, params: {tau: 0.1}}
    - {label: CPO, name: cpo, params: {beta: 0.1, alpha: 1.0}}
    - {label: ORPO, name: orpo, params: {lam: 0.1, squash_density: true}}
    - {label: SimPO, name: simpo, params: {beta: 2.0, gamma: 10.0}}
  agents: 25
  episodes: 100
  seed: 1
output_dir: runs/discover/hopper-1s-learned-mixed
seed: 0
