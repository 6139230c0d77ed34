# The CPU preset with an equal tuning budget (docs/discovery.md, "Equal tuning budgets"): before the
# fresh-seed comparison, every baseline row with numeric hyper-parameters (DPO's beta, IPO's tau, CPO's
# alpha and beta, ORPO's lambda, SimPO's and both TA-MPO rows' beta and gamma) gets the found objective's
# own search on noisy-0.3: Open-ES, 8 members, 20 generations, 160 training runs, its own seed (2). SFT
# has nothing to tune; stage learning rates are not tuned. Run to the end in 101 minutes on a 2-core CPU
# (a one-stage row's tuning 12-15 min, a two-step row's 4.5-7.5); docs/discovery.md has the table.
#     mpo discover recipes/discover/tla_noisy03_cpu_tuned.yaml
base: tla_noisy03_cpu.yaml
name: tla-noisy03-cpu-tuned
description: "TLA noisy-0.3: CPO's alpha and beta by Open-ES, baselines tuned with the same budget"
comparison:
  tuning: {}  # the search's strategy, population and generations, on the search's setting
output_dir: runs/discover/tla-noisy03-cpu-tuned
