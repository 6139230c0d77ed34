# Verifiable-instruction bench row: ORPO, one preference stage from the instruct model.
base: _base.yaml
name: smollm2-orpo
description: SmolLM2, ORPO
objective: {name: orpo, params: {lam: 0.1, length_normalize: true}}
