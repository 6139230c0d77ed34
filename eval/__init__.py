"""AlpacaEval evaluation of fine-tuned LLMs: generate outputs, judge them, tabulate runs (Table 2).

Built on the ``alpaca_eval`` package (its ``evaluate``, annotator config format, prompt templates,
completion parsers and metrics); this package adds what it lacks or what breaks offline:

    eval.records     instruction sets and outputs on disk (AlpacaEval's JSON format), the matching check
    eval.official    the official 805-instruction set, GPT-4 reference outputs and length-control files
                     from the Hub (or its local cache), fetched without ``datasets`` scripts
    eval.generate    outputs of a base model + LoRA adapter (or a training run's folder), batched,
                     resumable, with the chat template and the generation settings recorded
    eval.judges      judge configs (``eval/judges/<name>/configs.yaml``) and their resolution;
    eval.judges.hf_local   a local Hugging Face judge: one forward pass, log-probabilities of the answer
                     tokens (so AlpacaEval's weighted win rate works)
    eval.alpaca      ``alpaca_eval.evaluate`` on model and reference outputs; win rate, standard error,
                     length-controlled win rate where valid; leaderboard row, annotations and summary
    eval.report      several runs in the layout of Table 2 (Markdown and CSV)
    eval.cli         ``mpo eval generate | alpaca | report``

Importing ``eval`` or ``eval.cli`` loads nothing heavy; torch, transformers and alpaca_eval load inside
the functions that need them. See docs/eval.md.
"""
