# The verifiable-instruction bench's whole grid: SmolLM2-135M-Instruct aligned on its own samples with
# every Table 2 objective, TA-MPO (1)(2)(3), SFT on the chosen answers and the two objectives
# discovered on the MuJoCo bench (CPO's coefficients, and the learned 1S-MPO), on three settings (the
# checkers' labels, 30% of them flipped, and a judge biased to length), two seeds, at the quick
# preset's prompts (120 training, 100 held out): 66 cells, about 3.6 h with two cells at once on 2 CPU
# cores with avx512_bf16 (--workers 2; about 5.5 min a cell on base and noisy, 59 pairs, and 9 on
# length, 120 pairs, one thread each; 8.8 h in fp32 before the trainer scored only completions and
# computed each prompt once). Resumable per cell (run the same command again after an interruption);
# cells run seed 0 first, and ifeval.md is rewritten after each one (marked partial until DONE).
#     mpo bench-llm recipes/bench_llm/ifeval_grid.yaml --workers 2
# More prompts, same code: ifeval_grid_large.yaml.
base: ifeval_quick.yaml
name: ifeval_grid
description: SmolLM2-135M-Instruct on verifiable instructions, the whole grid (11 objectives x 3 settings x 2 seeds)
settings:
  - {name: base, kind: base}
  - {name: noisy-0.3, kind: noisy, flip: 0.3}
  - {name: length, kind: length}
objectives:
  - {recipe: ../llm/smollm2/sft.yaml}
  - {recipe: ../llm/smollm2/dpo.yaml}
  - {recipe: ../llm/smollm2/ipo.yaml}
  - {recipe: ../llm/smollm2/cpo.yaml}
  - {recipe: ../llm/smollm2/orpo.yaml}
  - {recipe: ../llm/smollm2/simpo.yaml}
  - {recipe: ../llm/smollm2/ta-mpo-1-linear.yaml}
  - {recipe: ../llm/smollm2/ta-mpo-2-quadratic.yaml}
  - {recipe: ../llm/smollm2/ta-mpo-3-sigmoid.yaml}
  - {recipe: ../llm/smollm2/discovered-tla-noisy03.yaml, label: discovered on TLA noisy-0.3}
  - {recipe: ../llm/smollm2/discovered-tla-1s-learned-noisy03.yaml, label: learned on TLA noisy-0.3}
seeds: 2
