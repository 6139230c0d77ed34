# The thesis's judge (MPO chapter, section 5 and Table 2): Llama-3.1-70B-Instruct, weighted AlpacaEval 2
# annotator (same prompt and parser as `weighted_alpaca_eval_gpt4_turbo`, which the length-controlled
# win rate is calibrated for), served by vLLM's OpenAI-compatible server and queried through
# AlpacaEval's own `openai_completions` with logprobs (as in alpaca_eval's
# `weighted_alpaca_eval_vllm_llama3_70b`, with the 3.1 model).
#
# Needs: a running server, e.g. on a node with 2+ 80 GB GPUs
#   vllm serve meta-llama/Llama-3.1-70B-Instruct --tensor-parallel-size 2 --max-model-len 8192 --api-key token-abc123
# then
#   export OPENAI_API_KEY=token-abc123
#   mpo eval alpaca RUN --judge vllm_llama31_70b [--judge-base-url http://HOST:8000/v1]
# The model name below must be the name the server was started with (--judge-model to change it).
vllm_llama31_70b:
  prompt_template: "alpaca_eval_clf_gpt4_turbo/alpaca_eval_clf.txt"
  fn_completions: "openai_completions"
  completions_kwargs:
    model_name: "meta-llama/Llama-3.1-70B-Instruct"
    max_tokens: 1
    temperature: 1            # the answer is read from logprobs, not sampled text
    logprobs: true
    top_logprobs: 5
    requires_chatml: true
    client_kwargs:
      base_url: "http://localhost:8000/v1"
  fn_completion_parser: "logprob_parser"
  completion_parser_kwargs:
    numerator_token: "m"
    denominator_tokens: ["m", "M"]
    is_binarize: false
  completion_key: "completions_all"
  batch_size: 1
