# ORPO on mistralai/Mistral-7B-v0.3 with argilla/dpo-mix-7k: 4 epochs at 5e-5, lambda 0.05 (TRL's beta).
# MPO chapter, section 5 / appendix K; a Table 2 column. Shared settings: _base/table2.yaml.
kind: llm
base: _base/table2.yaml
name: mistral-7b-v0.3_dpo-mix-7k_orpo
description: ORPO, mistralai/Mistral-7B-v0.3, argilla/dpo-mix-7k
model: {name_or_path: mistralai/Mistral-7B-v0.3, dtype: bfloat16, attn_implementation: sdpa}
data:
  train:
    - {name: argilla/dpo-mix-7k, split: train, columns: {prompt: null, chosen: chosen, rejected: rejected}}
objective: {name: orpo, params: {lam: 0.05, length_normalize: true}}
stages:
  - {name: po, kind: po, epochs: 4, learning_rate: 5.0e-5}
output_dir: runs/llm/mistral-7b-v0.3_dpo-mix-7k_orpo
