# LLM bench row: CPO (one stage, the settings of _base.yaml).
base: _base.yaml
name: synthetic-cpo
description: LLM bench, CPO
objective: {name: cpo, params: {beta: 0.1, alpha: 1.0, length_normalize: true}}
