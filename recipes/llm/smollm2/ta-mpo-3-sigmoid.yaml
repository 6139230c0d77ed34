# Verifiable-instruction bench row: TA-MPO (3) sigmoid, one preference stage from the instruct model.
base: _base.yaml
name: smollm2-ta-mpo-3-sigmoid
description: SmolLM2, TA-MPO (3) sigmoid
objective: {name: ta_mpo, params: {beta: 0.1, gamma: 0.025, schedule: sigmoid, length_normalize: true}}
