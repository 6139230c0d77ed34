# Verifiable-instruction bench row: the learned 1S-MPO objective (g, psi, phi^-1) that mpo discover found on the MuJoCo
# bench (TLA noisy 0.3, recipes/discover/tla_1s_learned_noisy03_cpu.yaml; docs/discovery.md), trained
# unchanged from its objective file.
base: _base.yaml
name: smollm2-discovered-tla-1s-learned-noisy03
description: SmolLM2, the learned objective (g, psi, phi^-1) discovered on TLA noisy 0.3
objective: {file: ../../discover/found/tla-1s-learned-noisy03-cpu.json}
