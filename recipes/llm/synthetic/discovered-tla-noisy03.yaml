# LLM bench row: the objective mpo discover found on the MuJoCo bench (TLA, noisy 0.3; docs/discovery.md),
# trained unchanged from its objective file.
base: _base.yaml
name: synthetic-discovered-tla-noisy03
description: LLM bench, the objective discovered on TLA noisy 0.3
objective: {file: ../../discover/found/tla-noisy03-cpu.json}
