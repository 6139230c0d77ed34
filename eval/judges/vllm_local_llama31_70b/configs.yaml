# Llama-3.1-70B-Instruct run inside this process by vLLM (alpaca_eval's `vllm_local_completions`),
# with AlpacaEval's ranking prompt and parser (as alpaca_eval's `alpaca_eval_vllm_llama3_70b_fn`).
# No server needed, but the preferences are discrete (1 or 2), not weighted: use `vllm_llama31_70b`
# to reproduce the thesis's weighted and length-controlled numbers.
#
# Needs: `pip install vllm` (not in this project's lock), 2+ 80 GB GPUs, the weights on disk or in the HF cache.
vllm_local_llama31_70b:
  prompt_template: "alpaca_eval_vllm_llama3_70b_fn/alpaca_eval_fn.txt"
  fn_completions: "vllm_local_completions"
  completions_kwargs:
    model_name: "meta-llama/Llama-3.1-70B-Instruct"
    model_kwargs:
      tokenizer_mode: "auto"
      max_model_len: 8192
      tensor_parallel_size: 2
    is_chatml_prompt: true
    max_new_tokens: 100
    temperature: 0.0
    top_p: 1.0
    batch_size: 128
  fn_completion_parser: "ranking_parser"
  batch_size: 1
