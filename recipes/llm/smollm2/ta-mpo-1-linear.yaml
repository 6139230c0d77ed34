# Verifiable-instruction bench row: TA-MPO (1) linear, one preference stage from the instruct model.
base: _base.yaml
name: smollm2-ta-mpo-1-linear
description: SmolLM2, TA-MPO (1) linear
objective: {name: ta_mpo, params: {beta: 0.1, gamma: 0.025, schedule: linear, length_normalize: true}}
