# The verifiable-instruction task's programmatic judge (bench_llm's IFEval-kind task, docs/bench_llm.md):
# both outputs are scored by lm-eval's IFEval checkers on the prompt's constraints; the output that
# follows more of them (prompt-level strict, then the share of instructions, strict then loose) wins,
# equal scores are a draw. It answers with the log-probabilities of "m" (output 1 better) and "M" that
# AlpacaEval's logprob_parser reads. No model, no network.
# fn_true_reward (an mpo extension) adds IFEval's four accuracies of the model's outputs to the summary
# (its mean: prompt-level strict accuracy, as a fraction). completions_kwargs.prompts_file names the prompt
# records (a JSON list of {prompt, instruction_id_list, kwargs}); the bench sets it.
ifeval:
  prompt_template: "ifeval/prompt.txt"
  fn_completions: "bench_llm.ifeval_judge:completions"
  fn_true_reward: "bench_llm.ifeval_judge:true_reward"
  completions_kwargs:
    prompts_file: null
  fn_completion_parser: "logprob_parser"
  completion_parser_kwargs:
    numerator_token: "m"
    denominator_tokens: ["m", "M"]
    is_binarize: false
  completion_key: "completions_all"
  batch_size: 1
