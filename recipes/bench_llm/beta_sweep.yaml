# Is a preference term's weight at this scale what keeps CPO, ORPO and TA-MPO next to SFT in the quick
# start? The same data, models and seeds (the quick start's cache), each one-step objective at three
# weights of its preference term (docs/bench_llm.md, "Results").
base: quickstart.yaml
name: beta_sweep
description: CPO, ORPO and TA-MPO (3) at three weights of their preference term
objectives:
  - {recipe: ../llm/synthetic/cpo.yaml, label: CPO beta 0.1}
  - {recipe: ../llm/synthetic/cpo.yaml, label: CPO beta 1, overrides: [objective.params.beta=1.0]}
  - {recipe: ../llm/synthetic/cpo.yaml, label: CPO beta 5, overrides: [objective.params.beta=5.0]}
  - {recipe: ../llm/synthetic/orpo.yaml, label: ORPO lambda 0.1}
  - {recipe: ../llm/synthetic/orpo.yaml, label: ORPO lambda 1, overrides: [objective.params.lam=1.0]}
  - {recipe: ../llm/synthetic/orpo.yaml, label: ORPO lambda 5, overrides: [objective.params.lam=5.0]}
  - {recipe: ../llm/synthetic/ta-mpo-3-sigmoid.yaml, label: TA-MPO (3) beta 0.1}
  - {recipe: ../llm/synthetic/ta-mpo-3-sigmoid.yaml, label: TA-MPO (3) beta 1, overrides: [objective.params.beta=1.0]}
  - {recipe: ../llm/synthetic/ta-mpo-3-sigmoid.yaml, label: TA-MPO (3) beta 5, overrides: [objective.params.beta=5.0]}
