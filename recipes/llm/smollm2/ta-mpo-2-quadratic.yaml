# Verifiable-instruction bench row: TA-MPO (2) quadratic, one preference stage from the instruct model.
base: _base.yaml
name: smollm2-ta-mpo-2-quadratic
description: SmolLM2, TA-MPO (2) quadratic
objective: {name: ta_mpo, params: {beta: 0.1, gamma: 0.025, schedule: quadratic, length_normalize: true}}
