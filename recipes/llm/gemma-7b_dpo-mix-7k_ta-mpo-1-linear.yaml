# TA-MPO (1), alpha(t) = t on google/gemma-7b with argilla/dpo-mix-7k: 4 epochs at 5e-5, beta 0.05.
# MPO chapter, section 5 / appendix K; a Table 2 column. Shared settings: _base/table2.yaml.
kind: llm
base: _base/table2.yaml
name: gemma-7b_dpo-mix-7k_ta-mpo-1-linear
description: TA-MPO (1), alpha(t) = t, google/gemma-7b, argilla/dpo-mix-7k
model: {name_or_path: google/gemma-7b, dtype: bfloat16, attn_implementation: sdpa}
data:
  train:
    - {name: argilla/dpo-mix-7k, split: train, columns: {prompt: null, chosen: chosen, rejected: rejected}}
objective: {name: ta_mpo, params: {beta: 0.05, gamma: 0.025, schedule: linear, length_normalize: true}}
stages:
  - {name: po, kind: po, epochs: 4, learning_rate: 5.0e-5}
output_dir: runs/llm/gemma-7b_dpo-mix-7k_ta-mpo-1-linear
