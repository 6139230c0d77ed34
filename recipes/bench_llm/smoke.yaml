# The LLM bench's whole chain in seconds (CI): a tiny model, generators trained for a few steps, two
# objectives on two settings, one seed. Same code path as quickstart.yaml, smaller settings.
base: quickstart.yaml
name: smoke
description: the whole chain in seconds (CI)
model: {hidden: 32, layers: 1, heads: 2, intermediate: 64, max_positions: 96}
generators:
  rows: 64
  overrides: [stages.0.epochs=1, training.logging_steps=1]
dataset:
  rows: 16
  cache_dir: runs/bench_llm_cache/smoke
settings:
  - {name: base, kind: base}
  - {name: noisy-0.3, kind: noisy, flip: 0.3}
objectives:
  - {recipe: ../llm/synthetic/sft.yaml, overrides: [stages.0.epochs=1]}
  - {recipe: ../llm/synthetic/dpo.yaml, overrides: [stages.0.epochs=1]}
seeds: 1
evaluation:
  instructions: 10
  max_new_tokens: 8
