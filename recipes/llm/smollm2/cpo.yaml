# Verifiable-instruction bench row: CPO, one preference stage from the instruct model.
base: _base.yaml
name: smollm2-cpo
description: SmolLM2, CPO
objective: {name: cpo, params: {beta: 0.1, alpha: 1.0, length_normalize: true}}
