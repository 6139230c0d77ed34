# Verifiable-instruction bench row: DPO, one preference stage from the instruct model.
base: _base.yaml
name: smollm2-dpo
description: SmolLM2, DPO
objective: {name: dpo, params: {beta: 0.1}}
