# LLM bench row: TA-MPO (1), the linear schedule from SFT to preference optimisation (one stage).
base: _base.yaml
name: synthetic-ta-mpo-1-linear
description: LLM bench, TA-MPO (1) linear
objective: {name: ta_mpo, params: {beta: 0.1, gamma: 0.025, schedule: linear, length_normalize: true}}
