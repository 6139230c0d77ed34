# LLM bench row: TA-MPO (2), the quadratic schedule from SFT to preference optimisation (one stage).
base: _base.yaml
name: synthetic-ta-mpo-2-quadratic
description: LLM bench, TA-MPO (2) quadratic
objective: {name: ta_mpo, params: {beta: 0.1, gamma: 0.025, schedule: quadratic, length_normalize: true}}
