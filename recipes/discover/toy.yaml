# A seconds-long search for CI and for trying the command: CPO's alpha and beta on a tiny TLA dataset.
#     mpo discover recipes/discover/toy.yaml
kind: discover
name: toy
description: "toy: 2 generations of 4 members on 16 rows of 40-step TLA trajectories"
task: tla
agents: {good: tla_target, bad: ant_original}
dataset: {rows: 16, trajectory_length: 40, judge_temperature: 10.0, cache_dir: runs/bench_cache}
setting: {name: noisy-0.3, kind: noisy, flip: 0.3}
search:
  space: coefficients
  objective: {name: cpo, params: {alpha: 1.0, beta: 0.1}}
  coefficients: [alpha, beta]
strategy: {name: open_es, population: 4, sigma: 0.3, sigma_decay: 0.99, learning_rate: 0.1}
generations: 2
training: {epochs: 2, sft_epochs: 1, minibatch_size: 2, learning_rate: 1.0e-3, max_grad_norm: 1.3, init: bad}
fitness: {episodes: 2, engine: mujoco, deterministic: false, episode_length: 40}
comparison:
  baselines:
    - {label: SFT, name: sft}
    - {label: DPO, name: dpo, params: {beta: 0.1}}
  agents: 2
  episodes: 2
  seed: 1
output_dir: runs/discover/toy
seed: 0
