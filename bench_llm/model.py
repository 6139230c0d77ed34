"""The bench's tokenizer and untrained base model, written as Hugging Face folders that recipes name by path.

The tokenizer is character-level over the task's alphabet (``task.ALPHABET``) plus the special tokens
of the zephyr chat layout (``llm.recipe.CHAT_TEMPLATES["zephyr"]``), so a prompt's tokens are a prefix
of its prompt-plus-answer tokens (TRL splits them that way). The model is a small Llama initialised
from a seed; the generators are trained from it by ``mpo train`` (``generators.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from llm.recipe import CHAT_TEMPLATES

from .task import ALPHABET

SPECIAL = {"pad": "<pad>", "unk": "<unk>", "bos": "<s>", "eos": "</s>"}
ROLE_TOKENS = ("<|user|>", "<|assistant|>", "<|system|>")


@dataclass
class ModelShape:
    """A Llama small enough to train from scratch on 2 CPU cores in minutes."""

    hidden: int = 128
    layers: int = 2
    heads: int = 4
    intermediate: int = 256
    max_positions: int = 128

    def __post_init__(self):
        from mpo.errors import ConfigError, check_positive

        check_positive(self, integers=("hidden", "layers", "heads", "intermediate", "max_positions"))
        if self.hidden % self.heads:
            raise ConfigError(f"hidden ({self.hidden}) must be a multiple of heads ({self.heads})")


def build_tokenizer():
    """A fast character-level tokenizer with pad/unk/bos/eos, the role tokens and the zephyr template."""
    from tokenizers import Regex, Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    chars = sorted(set(ALPHABET) | {"\n"})
    vocab = {t: i for i, t in enumerate([*SPECIAL.values(), *ROLE_TOKENS, *chars])}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token=SPECIAL["unk"]))
    tok.pre_tokenizer = pre_tokenizers.Split(Regex("."), behavior="isolated")  # every character a token
    tok.decoder = decoders.Fuse()  # and decoding joins them back without spaces
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, pad_token=SPECIAL["pad"], unk_token=SPECIAL["unk"],
                                   bos_token=SPECIAL["bos"], eos_token=SPECIAL["eos"],
                                   additional_special_tokens=list(ROLE_TOKENS))
    fast.chat_template = CHAT_TEMPLATES["zephyr"]
    return fast


def save_base_model(folder, shape: ModelShape, seed: int) -> Path:
    """The tokenizer and a freshly initialised Llama of ``shape`` (seeded), saved with save_pretrained."""
    import torch
    from transformers import LlamaConfig, LlamaForCausalLM

    folder = Path(folder)
    tok = build_tokenizer()
    config = LlamaConfig(
        vocab_size=len(tok), hidden_size=shape.hidden, intermediate_size=shape.intermediate,
        num_hidden_layers=shape.layers, num_attention_heads=shape.heads, num_key_value_heads=shape.heads,
        max_position_embeddings=shape.max_positions, pad_token_id=tok.pad_token_id, bos_token_id=tok.bos_token_id,
        eos_token_id=tok.eos_token_id, tie_word_embeddings=True)
    torch.manual_seed(seed)
    model = LlamaForCausalLM(config)
    model.save_pretrained(folder)
    tok.save_pretrained(folder)
    return folder
