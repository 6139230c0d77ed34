# The LLM bench's full grid (docs/bench_llm.md): the synthetic task, a 2-layer Llama and its two
# generators trained from scratch (cached), 512 preference pairs per setting, eleven objectives x three
# settings x three seeds with LoRA, judged by the task's Bradley-Terry judge through AlpacaEval.
# `mpo bench-llm recipes/bench_llm/quickstart.yaml` runs it all on a 2-core CPU.
kind: llm_bench
name: quickstart
description: eleven objectives x base, noisy 0.3, mixed; 3 seeds; 2-core CPU
task:
  kinds: [add, sort, reverse, count, wrap]
  length_bias: 0.3
  judge_temperature: 0.1
model: {hidden: 128, layers: 2, heads: 4, intermediate: 256, max_positions: 128}
generators:
  recipe: ../llm/synthetic/generator.yaml
  rows: 6000
  good: {error_rate: 0.0, verbose_rate: 0.0}
  bad: {error_rate: 0.6, verbose_rate: 0.5}
dataset:
  rows: 512
  temperature: 1.0
  max_new_tokens: 32
  cache_dir: runs/bench_llm_cache
settings:
  - {name: base, kind: base}
  - {name: noisy-0.3, kind: noisy, flip: 0.3}
  - {name: mixed, kind: mixed}
objectives:
  - {recipe: ../llm/synthetic/sft.yaml}
  - {recipe: ../llm/synthetic/dpo.yaml}
  - {recipe: ../llm/synthetic/ipo.yaml}
  - {recipe: ../llm/synthetic/cpo.yaml}
  - {recipe: ../llm/synthetic/orpo.yaml}
  - {recipe: ../llm/synthetic/simpo.yaml}
  - {recipe: ../llm/synthetic/ta-mpo-1-linear.yaml}
  - {recipe: ../llm/synthetic/ta-mpo-2-quadratic.yaml}
  - {recipe: ../llm/synthetic/ta-mpo-3-sigmoid.yaml}
  - {recipe: ../llm/synthetic/discovered-tla-noisy03.yaml, label: discovered on TLA noisy-0.3}
  - {recipe: ../llm/synthetic/discovered-tla-1s-learned-noisy03.yaml, label: learned on TLA noisy-0.3}
seeds: 3
evaluation:
  instructions: 200
  max_new_tokens: 32
  batch_size: 200
  judge: synthetic_task
seed: 0
