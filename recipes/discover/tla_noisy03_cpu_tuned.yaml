# The CPU preset with an equal tuning budget (docs/discovery.md, "Equal tuning budgets"): before the
# fresh-seed comparison, every baseline row with numeric hyper-parameters (DPO's beta, IPO's tau, CPO's
# alpha and beta, ORPO's lambda, SimPO's and both TA-MPO rows' beta and gamma) gets the found objective's
# own search on noisy-0.3: Open-ES, 8 members, 20 generations, 160 training runs, its own seed (2). SFT
# has nothing to tune; stage learning rates are not tuned. Each tuning search is about as long as the
# preset's search (22 minutes on a 2-core CPU), so this runs for about 3 hours there; not run yet.
#     mpo discover recipes/discover/tla_noisy03_cpu_tuned.yaml
base: tla_noisy03_cpu.yaml
name: tla-noisy03-cpu-tuned
description: "TLA noisy-0.3: CPO's alpha and beta by Open-ES, baselines tuned with the same budget"
comparison:
  tuning: {}  # the search's strategy, population and generations, on the search's setting
output_dir: runs/discover/tla-noisy03-cpu-tuned
