# LLM bench row: IPO, two-step as in the thesis's Table 2 recipes: SFT on the chosen responses,
# then the preference stage at a lower learning rate (its reference, where it has one, is the SFT stage's model).
base: _base.yaml
name: synthetic-ipo
description: LLM bench, SFT then IPO
objective: {name: ipo, params: {tau: 0.1}}
stages:
  - {name: sft, kind: sft, epochs: 2, learning_rate: 2.0e-3}
  - {name: po, kind: po, epochs: 1, learning_rate: 5.0e-4}
