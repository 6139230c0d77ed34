"""Tiny causal LMs, tokenizers and preference data built inside the tests (nothing is downloaded).

The preference is learnable: prompts ask for a colour; chosen answers name a colour ("red", ...),
rejected ones an animal. A model that has learned it gives chosen answers a higher likelihood.
"""

from __future__ import annotations

import random

COLOURS = ["red", "green", "blue", "yellow", "purple", "orange", "black", "white"]
ANIMALS = ["cat", "dog", "horse", "mouse", "bird", "fish", "cow", "sheep"]
FILLER = ["please", "name", "a", "colour", "tell", "me", "one", "now", "is", "my", "answer", "the", "i", "say",
          "which", "do", "you", "like", "good", "bad", "ok", "."]
SPECIAL = ["<pad>", "<unk>", "<bos>", "<eos>", "<|user|>", "<|assistant|>", "<|system|>"]

CHAT_TEMPLATE = (
    "{% for m in messages %}<|{{ m['role'] }}|> {{ m['content'] }} {% if m['role'] == 'assistant' %}<eos> {% endif %}"
    "{% endfor %}{% if add_generation_prompt %}<|assistant|> {% endif %}"
)


def tiny_tokenizer():
    """A word-level fast tokenizer with pad/eos/bos and a chat template."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    vocab = {w: i for i, w in enumerate(SPECIAL + COLOURS + ANIMALS + FILLER)}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok, pad_token="<pad>", unk_token="<unk>", bos_token="<bos>", eos_token="<eos>",
    )
    fast.chat_template = CHAT_TEMPLATE
    return fast


def tiny_llama(tokenizer, seed: int = 0, hidden: int = 64, layers: int = 2):
    """A randomly initialised 2-layer Llama with the tokenizer's vocabulary."""
    import torch
    from transformers import LlamaConfig, LlamaForCausalLM

    torch.manual_seed(seed)
    config = LlamaConfig(
        vocab_size=len(tokenizer), hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=layers,
        num_attention_heads=4, num_key_value_heads=4, max_position_embeddings=128,
        pad_token_id=tokenizer.pad_token_id, bos_token_id=tokenizer.bos_token_id, eos_token_id=tokenizer.eos_token_id,
        tie_word_embeddings=False,
    )
    return LlamaForCausalLM(config)


def preference_rows(n: int = 64, seed: int = 0, conversational: bool = False) -> list[dict]:
    """Rows with prompt / chosen / rejected, as plain strings or in the messages format of dpo-mix-7k."""
    rng = random.Random(seed)
    rows = []
    for _ in range(n):
        prompt = " ".join(rng.sample(["please", "tell", "me", "name", "one", "now"], 3) + ["a", "colour"])
        chosen = f"my answer is {rng.choice(COLOURS)} ."
        rejected = f"my answer is {rng.choice(ANIMALS)} ."
        if conversational:
            user = {"role": "user", "content": prompt}
            rows.append({
                "prompt": [user],
                "chosen": [{"role": "assistant", "content": chosen}],
                "rejected": [{"role": "assistant", "content": rejected}],
            })
        else:
            rows.append({"prompt": prompt + " ", "chosen": chosen, "rejected": rejected})
    return rows


def instructions(n: int = 6, seed: int = 0) -> list[str]:
    rng = random.Random(seed)
    return [" ".join(rng.sample(["please", "tell", "me", "name", "one", "now"], 3) + ["a", "colour"]) for _ in range(n)]
