# LLM bench row: TA-MPO (3), the sigmoid schedule from SFT to preference optimisation (one stage).
base: _base.yaml
name: synthetic-ta-mpo-3-sigmoid
description: LLM bench, TA-MPO (3) sigmoid
objective: {name: ta_mpo, params: {beta: 0.1, gamma: 0.025, schedule: sigmoid, length_normalize: true}}
