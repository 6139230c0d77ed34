# LLM bench row: SIMPO, two-step as in the thesis's Table 2 recipes: SFT on the chosen responses,
# then the preference stage at a lower learning rate (its reference, where it has one, is the SFT stage's model).
base: _base.yaml
name: synthetic-simpo
description: LLM bench, SFT then SIMPO
objective: {name: simpo, params: {beta: 2.0, gamma: 1.0}}
stages:
  - {name: sft, kind: sft, epochs: 2, learning_rate: 2.0e-3}
  - {name: po, kind: po, epochs: 1, learning_rate: 5.0e-4}
