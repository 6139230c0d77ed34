# Issue 28: where AMPO's late decline on CartPole comes from. Figure 1's settings (ampo_figure1.yaml),
# CartPole-v1 only, 32 seeds, one row per hypothesis, each row one change against eq. (14)'s target as it
# was run before the fix (target: eq14):
#   mpo rl recipes/rl/ampo_decline_cpu.yaml
#   python benchmarks/ampo_decline.py runs/rl/ampo_decline_cpu    # decline statistics per row
# docs/rl.md ("AMPO's late decline") has the results.
base: ampo_figure1.yaml
name: ampo_decline_cpu
description: AMPO's late decline on CartPole, one hypothesis per row (Figure 1's settings, 32 seeds)
ampo:
  envs: [CartPole-v1]
  seeds: 32
  rows:
    - {name: negentropy, mirror_map: negentropy, settings: {target: eq14}}
    - {name: negentropy-grad_h, mirror_map: negentropy, settings: {target: grad_h}}
    - {name: negentropy-constant-lr, mirror_map: negentropy, settings: {target: eq14, anneal_lr: false}}
    - {name: negentropy-eta-growth, mirror_map: negentropy, eta_growth: 1.0075, settings: {target: eq14}}
    - {name: l2, mirror_map: l2, settings: {target: eq14}}
    - {name: l2-grad_h, mirror_map: l2, settings: {target: grad_h}}
    - {name: negentropy-grad_h-raw-advantages, mirror_map: negentropy, settings: {target: grad_h, normalize_advantages: false}}
