# CPO on mistralai/Mistral-7B-v0.3 with argilla/distilabel-capybara-dpo-7k-binarized: 4 epochs at 5e-5, beta 0.05.
# MPO chapter, section 5 / appendix K; not in Table 2 (the issue asks for both models on both datasets). Shared settings: _base/table2.yaml.
kind: llm
base: _base/table2.yaml
name: mistral-7b-v0.3_capybara-7k_cpo
description: CPO, mistralai/Mistral-7B-v0.3, argilla/distilabel-capybara-dpo-7k-binarized
model: {name_or_path: mistralai/Mistral-7B-v0.3, dtype: bfloat16, attn_implementation: sdpa}
data:
  train:
    - {name: argilla/distilabel-capybara-dpo-7k-binarized, split: train, columns: {prompt: null, chosen: chosen, rejected: rejected}}
objective: {name: cpo, params: {beta: 0.05, alpha: 1.0}}
stages:
  - {name: po, kind: po, epochs: 4, learning_rate: 5.0e-5}
output_dir: runs/llm/mistral-7b-v0.3_capybara-7k_cpo
