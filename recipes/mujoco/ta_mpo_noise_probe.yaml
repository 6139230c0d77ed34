# Why does TA-MPO (t^2) collapse at noise 0.3 in the quick start (docs/discovery.md, "TA-MPO at noise 0.3")?
# TA-MPO's preference term is log sigmoid(beta (lw - ll) - gamma) on trajectory log-likelihoods, whose
# margins here are thousands of nats: the sigmoid saturates at any beta the thesis uses, and late in training
# (alpha(t) -> 1) Adam normalises the gradient's scale away. Per-step log-likelihoods (length_normalize)
# bring the margins to order one. Same datasets, scale and seed as the quick start, on noisy-0.3:
#     mpo bench recipes/mujoco/ta_mpo_noise_probe.yaml
kind: mujoco
base: quickstart.yaml
name: ta_mpo_noise_probe
description: "TA-MPO (t^2) at noise 0.3: beta and per-step margins"
settings:
  - {name: noisy-0.3, kind: noisy, flip: 0.3}
objectives:
  - {label: SFT, name: sft}
  - {label: "TA-MPO (t^2), beta 1", name: ta_mpo, params: {beta: 1.0, schedule: quadratic}}
  - {label: "TA-MPO (t^2), beta 0.05", name: ta_mpo, params: {beta: 0.05, schedule: quadratic}}
  - {label: "TA-MPO (t^2), beta 0.001", name: ta_mpo, params: {beta: 0.001, schedule: quadratic}}
  - label: "TA-MPO (t^2), per-step, beta 1"
    name: ta_mpo
    params: {beta: 1.0, schedule: quadratic, length_normalize: true, sft_normalize: sum}
  - label: "TA-MPO (t^2), per-step, beta 10"
    name: ta_mpo
    params: {beta: 10.0, schedule: quadratic, length_normalize: true, sft_normalize: sum}
training: {agents: 8}
output_dir: runs/bench/ta_mpo_noise_probe
