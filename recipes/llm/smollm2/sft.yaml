# Verifiable-instruction bench row: SFT on the chosen responses (LoRA), the bench's SFT row.
base: _base.yaml
name: smollm2-sft
description: SmolLM2, SFT on chosen
objective: null
stages:
  - {name: sft, kind: sft, epochs: 2, learning_rate: 2.0e-4}
