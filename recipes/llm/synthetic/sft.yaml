# LLM bench row: SFT on the chosen responses (LoRA), the bench's SFT row.
base: _base.yaml
name: synthetic-sft
description: LLM bench, SFT on chosen
objective: null
stages:
  - {name: sft, kind: sft, epochs: 3, learning_rate: 2.0e-3}
