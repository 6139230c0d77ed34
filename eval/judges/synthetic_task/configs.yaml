# The synthetic task's programmatic judge (bench_llm, docs/bench_llm.md): a Bradley-Terry judge on the
# task's judged reward (correctness plus a known verbosity bias), answering with the log-probabilities
# of "m" (output 1 better) and "M" that AlpacaEval's logprob_parser reads, exactly like the weighted
# LLM judges. No model, no network: the truth is computable.
# fn_true_reward (an mpo extension, not an AlpacaEval key) adds the unbiased true reward of the
# model's outputs to the summary.
synthetic_task:
  prompt_template: "synthetic_task/prompt.txt"
  fn_completions: "bench_llm.judge:completions"
  fn_true_reward: "bench_llm.judge:true_reward"
  completions_kwargs:
    length_bias: 0.3
    temperature: 0.1
  fn_completion_parser: "logprob_parser"
  completion_parser_kwargs:
    numerator_token: "m"
    denominator_tokens: ["m", "M"]
    is_binarize: false
  completion_key: "completions_all"
  batch_size: 1
