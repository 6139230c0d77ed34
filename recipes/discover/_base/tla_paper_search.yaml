# What the thesis's TLA searches share (MPO chapter, section 3, appendix F, Tables 6 and 7); each search
# recipe in recipes/discover/ names this file as base: and sets its setting and search space.
# Table 7: Open-ES, 256 members (128 antithetic pairs), 256 generations, sigma 0.03 decaying by 0.999,
# Adam at 0.02. Fitness: the mean return of 100 episodes of the member's agent. Inner run: Table 6.
# Cost: about 76 minutes per generation on a 2-core CPU (docs/discovery.md); a GPU is the intended home
# (benchmarks/discover_generation.py times one generation).
kind: discover
task: tla
agents: {good: tla_target, bad: ant_original}
dataset: {rows: 1280, trajectory_length: 1000, judge_temperature: 10.0}
strategy: {name: open_es, population: 256, sigma: 0.03, sigma_decay: 0.999, learning_rate: 0.02}
generations: 256
training: {epochs: 12, sft_epochs: 10, minibatch_size: 2, learning_rate: 1.0e-3, max_grad_norm: 1.3, init: bad}
fitness: {episodes: 100, engine: mujoco, deterministic: false, episode_length: 1000}
comparison:
  # Table 1's settings and human-designed rows (their defaults: the thesis tuned them per setting and
  # lists no values), 25 fresh agents each, 100 episodes.
  settings:
    - {name: base, kind: base}
    - {name: mixed, kind: mixed}
    - {name: noisy-0.1, kind: noisy, flip: 0.1}
    - {name: noisy-0.3, kind: noisy, flip: 0.3}
  baselines:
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
  agents: 25
  episodes: 100
  seed: 1
seed: 0
