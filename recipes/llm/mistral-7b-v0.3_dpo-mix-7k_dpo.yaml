# DPO on mistralai/Mistral-7B-v0.3 with argilla/dpo-mix-7k: 3 epochs SFT at 5e-5, then 1 epoch DPO at 5e-7, beta 0.05.
# MPO chapter, section 5 / appendix K; a Table 2 column. Shared settings: _base/table2.yaml.
kind: llm
base: _base/table2.yaml
name: mistral-7b-v0.3_dpo-mix-7k_dpo
description: DPO, mistralai/Mistral-7B-v0.3, argilla/dpo-mix-7k
model: {name_or_path: mistralai/Mistral-7B-v0.3, dtype: bfloat16, attn_implementation: sdpa}
data:
  train:
    - {name: argilla/dpo-mix-7k, split: train, columns: {prompt: null, chosen: chosen, rejected: rejected}}
objective: {name: dpo, params: {beta: 0.05}}
stages:
  - {name: sft, kind: sft, epochs: 3, learning_rate: 5.0e-5}
  - {name: po, kind: po, epochs: 1, learning_rate: 5.0e-7}
output_dir: runs/llm/mistral-7b-v0.3_dpo-mix-7k_dpo
