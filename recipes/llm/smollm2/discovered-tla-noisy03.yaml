# Verifiable-instruction bench row: the objective mpo discover found on the MuJoCo bench (TLA, noisy 0.3;
# docs/discovery.md), trained unchanged from its objective file.
base: _base.yaml
name: smollm2-discovered-tla-noisy03
description: SmolLM2, the objective discovered on TLA noisy 0.3
objective: {file: ../../discover/found/tla-noisy03-cpu.json}
