# A discovered objective on mistralai/Mistral-7B-v0.3 with argilla/distilabel-capybara-dpo-7k-binarized: the
# answer of the learned-space CPU preset (recipes/discover/tla_1s_learned_noisy03_cpu.yaml: 1S-MPO with g, psi
# and phi^-1 learned, searched on the Three-Legged Ant with 30% flipped labels), loaded unchanged from its
# objective file. Its stage plan is a one-step objective's (1S-MPO has an SFT term): 4 epochs at 5e-5.
# Shared settings: _base/table2.yaml.
#     mpo train recipes/llm/mistral-7b-v0.3_capybara-7k_discovered-tla-1s-learned-noisy03.yaml
# Another search's answer: objective.file=runs/discover/<name>/objective.json
kind: llm
base: _base/table2.yaml
name: mistral-7b-v0.3_capybara-7k_discovered-tla-1s-learned-noisy03
description: discovered on TLA noisy-0.3 (learned 1S-MPO), mistralai/Mistral-7B-v0.3, argilla/distilabel-capybara-dpo-7k-binarized
model: {name_or_path: mistralai/Mistral-7B-v0.3, dtype: bfloat16, attn_implementation: sdpa}
data:
  train:
    - {name: argilla/distilabel-capybara-dpo-7k-binarized, split: train, columns: {prompt: null, chosen: chosen, rejected: rejected}}
objective: {file: ../discover/found/tla-1s-learned-noisy03-cpu.json}
stages:
  - {name: po, kind: po, epochs: 4, learning_rate: 5.0e-5}
output_dir: runs/llm/mistral-7b-v0.3_capybara-7k_discovered-tla-1s-learned-noisy03
