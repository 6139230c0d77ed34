# The LLM bench's generators (bench_llm, docs/bench_llm.md): a small Llama trained from scratch by
# supervised fine-tuning on demonstrations of the synthetic task (full fine-tuning, fp32, CPU).
# `mpo bench-llm` sets model.name_or_path (the seeded random base model), data.train.0.name (the
# demonstrations), output_dir and seed; the paths below are placeholders. By hand: mpo train this file
# model.name_or_path=<cache>/bench_llm-<key>/base_model data.train.0.name=<cache>/bench_llm-<key>/generators/good.jsonl
kind: llm
name: synthetic-generator
description: a generator of the synthetic task, trained from scratch (SFT, full fine-tuning)
model:
  name_or_path: runs/bench_llm_cache/base_model
  dtype: float32
tokenizer:
  chat_template: zephyr
peft: null
data:
  train:
    - name: runs/bench_llm_cache/demonstrations
stages:
  - {name: sft, kind: sft, epochs: 4, learning_rate: 3.0e-3}
training:
  per_device_train_batch_size: 64
  gradient_accumulation_steps: 1
  max_length: 64
  gradient_checkpointing: false
  precision: fp32
  lr_scheduler_type: cosine
  warmup_ratio: 0.05
  logging_steps: 20
  save_steps: 200
  save_total_limit: 1
  use_cpu: true
seed: 0
