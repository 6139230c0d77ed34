# Verifiable-instruction bench row: SimPO, one preference stage from the instruct model.
base: _base.yaml
name: smollm2-simpo
description: SmolLM2, SimPO
objective: {name: simpo, params: {beta: 2.0, gamma: 1.0}}
