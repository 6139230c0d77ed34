# Shared settings of the thesis's LLM runs (MPO chapter, section 5 and appendix K, Table 8). Every
# Table 2 recipe in recipes/llm/ inherits them with `base: _base/table2.yaml` and sets its model,
# dataset, objective and stages. On its own this file is a complete recipe too: gemma-7b on
# argilla/dpo-mix-7k with TA-MPO (3), the sigmoid schedule.
#
# From the thesis: LoRA r 128, alpha 256, dropout 0.05; max length 2048; batch 2 x gradient
# accumulation 32 = 64 pairs per update; 4 epochs at learning rate 5e-5 and beta 0.05 (one-stage
# objectives); DPO and SimPO: 3 epochs SFT at 5e-5, then 1 epoch at 5e-7 with beta 0.05.
# Where the thesis is silent (scheduler, warmup, optimizer, chat template, SimPO's and TA-MPO's gamma,
# CPO's alpha, ORPO's lambda, length normalisation), docs/llm.md says what was chosen and why.
kind: llm
name: table2-base
description: gemma-7b, argilla/dpo-mix-7k, TA-MPO (3) sigmoid schedule
model:
  name_or_path: google/gemma-7b
  dtype: bfloat16
  attn_implementation: sdpa
tokenizer:
  chat_template: zephyr
peft:
  r: 128
  lora_alpha: 256
  lora_dropout: 0.05
  target_modules: all-linear
data:
  train:
    - name: argilla/dpo-mix-7k
      split: train
      columns: {prompt: null, chosen: chosen, rejected: rejected}
objective:
  name: ta_mpo
  params: {beta: 0.05, gamma: 0.025, schedule: sigmoid, length_normalize: true}
stages:
  - {name: po, kind: po, epochs: 4, learning_rate: 5.0e-5}
training:
  per_device_train_batch_size: 2
  per_device_eval_batch_size: 2
  gradient_accumulation_steps: 32
  max_length: 2048
  gradient_checkpointing: true
  precision: bf16
  optim: adamw_torch
  lr_scheduler_type: cosine
  warmup_ratio: 0.1
  weight_decay: 0.0
  max_grad_norm: 1.0
  logging_steps: 10
  save_steps: 50
  save_total_limit: 2
seed: 42
