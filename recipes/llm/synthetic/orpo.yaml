# LLM bench row: ORPO (one stage), length-normalised as in the Table 2 recipes.
base: _base.yaml
name: synthetic-orpo
description: LLM bench, ORPO
objective: {name: orpo, params: {lam: 0.1, length_normalize: true}}
