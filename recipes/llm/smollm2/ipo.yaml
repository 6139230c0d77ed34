# Verifiable-instruction bench row: IPO, one preference stage from the instruct model.
base: _base.yaml
name: smollm2-ipo
description: SmolLM2, IPO
objective: {name: ipo, params: {tau: 0.1}}
