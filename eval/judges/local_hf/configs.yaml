# Local Hugging Face judge, weighted (AlpacaEval 2 style): the judge reads AlpacaEval's own
# `alpaca_eval_clf` prompt (from the alpaca_eval package) and answers with one token, "m" (the first
# output is better) or "M" (the second is). Our completion function runs one forward pass and returns
# the log-probabilities of those two tokens; AlpacaEval's `logprob_parser` turns them into a
# preference in [1, 2] (is_binarize: false), so the win rate is the weighted one.
#
# Needs: torch + transformers, the judge's weights on disk or in the HF cache, ideally a GPU.
# Override the model with `mpo eval alpaca --judge local_hf --judge-model PATH_OR_NAME`, other keys with
# `--judge-set completions_kwargs.batch_size=8`.
local_hf:
  prompt_template: "alpaca_eval_clf_gpt4_turbo/alpaca_eval_clf.txt"   # resolved in alpaca_eval's configs
  fn_completions: "eval.judges.hf_local:hf_logprob_completions"       # ours (module:function)
  completions_kwargs:
    model_name: "meta-llama/Llama-3.1-8B-Instruct"
    answer_tokens: ["m", "M"]
    dtype: "bfloat16"
    device: "auto"
    batch_size: 4
    is_chatml_prompt: true
  fn_completion_parser: "logprob_parser"
  completion_parser_kwargs:
    numerator_token: "m"
    denominator_tokens: ["m", "M"]
    is_binarize: false
  completion_key: "completions_all"
  batch_size: 1
