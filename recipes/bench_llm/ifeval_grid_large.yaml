# The whole grid at two and a half times the training prompts and one and a half times the held-out
# prompts (300 and 150): about 150 pairs on base and noisy, 300 on length. About 23 h on 2 CPU cores
# (estimated from the quick preset's rates, docs/bench_llm.md): a GPU's run, or a long CPU one.
#     mpo bench-llm recipes/bench_llm/ifeval_grid_large.yaml
base: ifeval_grid.yaml
name: ifeval_grid_large
description: SmolLM2-135M-Instruct on verifiable instructions, the whole grid at 300 training and 150 held-out prompts
prompts: {train: 300, held_out: 150}
