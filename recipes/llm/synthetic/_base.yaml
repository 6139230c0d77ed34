# Shared settings of the LLM bench's preference runs (bench_llm, docs/bench_llm.md): LoRA on the bad
# generator (the start model, already supervised fine-tuned: model.is_sft_checkpoint), fp32 on CPU.
# Each objective's file in this folder inherits them and sets the objective and stages, as the Table 2
# recipes do with _base/table2.yaml. `mpo bench-llm` sets model.name_or_path, data.train.0.name,
# output_dir and seed for each cell of its grid; the paths below are placeholders. By hand:
# mpo train recipes/llm/synthetic/dpo.yaml model.name_or_path=<cache>/bench_llm-<key>/generators/bad/model
#   data.train.0.name=runs/bench_llm/quickstart/data/base/train.jsonl output_dir=runs/llm/synthetic-dpo
kind: llm
name: synthetic-base
description: LLM bench preference run (CPO)
model:
  name_or_path: runs/bench_llm_cache/start_model
  dtype: float32
  is_sft_checkpoint: true
tokenizer:
  chat_template: zephyr
peft:
  r: 16
  lora_alpha: 32
  lora_dropout: 0.0
  target_modules: all-linear
data:
  train:
    - name: runs/bench_llm_cache/preferences
objective:
  name: cpo
  params: {beta: 0.1, alpha: 1.0, length_normalize: true}
stages:
  - {name: po, kind: po, epochs: 3, learning_rate: 2.0e-3}
training:
  per_device_train_batch_size: 32
  gradient_accumulation_steps: 1
  max_length: 64
  gradient_checkpointing: false
  precision: fp32
  lr_scheduler_type: cosine
  warmup_ratio: 0.05
  logging_steps: 5
  save_steps: 1000
  save_total_limit: 1
  use_cpu: true
seed: 0
