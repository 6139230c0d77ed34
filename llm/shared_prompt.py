"""One forward per preference pair: the prompt once, chosen and rejected both attending to it.

TRL's collator gives a batch of ``2B`` rows, ``prompt + chosen`` for each pair and then ``prompt +
rejected``, right-padded to the longest. So every prompt goes through the model twice, and every row
is padded to the batch's longest sequence. Packed instead, pair ``i`` is one row

    prompt[:-1] | prompt[-1] chosen | prompt[-1] rejected
    0 .. p-2    | p-1 .. p+c-1      | p-1 .. p+r-1          (position ids)

in which the chosen part attends to the prompt and to itself, the rejected part to the prompt and to
itself and never to the chosen part (a 4-D attention mask), and the prompt's last token is repeated
so that it can predict the first token of both answers. Every completion token then sees exactly
the tokens and positions it sees in TRL's layout: the same log-likelihoods, computed on about 0.6-0.75
of the positions (``benchmarks/shared_prompt.py``). The idea is the "prefix sharing" of Wang et al.
(2024), "Accelerating Direct Preference Optimization with Prefix Sharing".

``pack`` builds the packed batch from TRL's (``None`` when a pair's rows do not share a right-padded
prompt, so the caller keeps TRL's layout); ``unpack`` puts per-token outputs back into TRL's
``(2B, L - 1)`` layout, so everything downstream (log-likelihoods, lengths, logged metrics) is
unchanged. The mask needs an attention that takes an arbitrary mask (``sdpa`` or ``eager``; Flash
Attention takes none).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from llm.recipe import ATTENTION_WITH_MASKS  # noqa: F401  (re-exported: what the trainer checks the model against)


class Packed(NamedTuple):
    input_ids: torch.Tensor  # (B, T)
    position_ids: torch.Tensor  # (B, T)
    attention_mask: torch.Tensor  # (B, 1, T, T), True where a query may attend to a key
    shift_labels: torch.Tensor  # (B, T): the next token each position predicts, -100 where none
    spans: tuple  # per pair (p, c, r): prompt, chosen and rejected lengths
    shape: tuple  # TRL's (2B, L)


def _prompt_length(attention: torch.Tensor, completion: torch.Tensor) -> int | None:
    """The prompt's length if the row is prompt, then completion, then padding; else None."""
    n = int(attention.sum())
    p = int((attention.bool() & ~completion.bool()).sum())
    if n == 0 or p == 0 or not bool(attention[:n].all()) or not bool(completion[p:n].all()):
        return None
    return p


def pack(input_ids: torch.Tensor, attention_mask: torch.Tensor, completion_mask: torch.Tensor,
         pad_token_id: int = 0) -> Packed | None:
    """TRL's ``(2B, L)`` preference batch as ``B`` rows of one pair each (module docstring), or ``None``
    if some pair's chosen and rejected rows do not start with the same right-padded prompt."""
    rows, width = input_ids.shape
    half = rows // 2
    if rows != 2 * half or half == 0:
        return None
    spans = []
    for i in range(half):
        j = half + i
        p = _prompt_length(attention_mask[i], completion_mask[i])
        if p is None or p != _prompt_length(attention_mask[j], completion_mask[j]):
            return None
        if not torch.equal(input_ids[i, :p], input_ids[j, :p]):
            return None
        spans.append((p, int(completion_mask[i].sum()), int(completion_mask[j].sum())))

    total = max(p + c + 1 + r for p, c, r in spans)
    device = input_ids.device
    ids = torch.full((half, total), pad_token_id, dtype=input_ids.dtype, device=device)
    pos = torch.zeros((half, total), dtype=torch.long, device=device)
    labels = torch.full((half, total), -100, dtype=input_ids.dtype, device=device)
    # Every position attends at least to itself, padding included: a row of the mask with no key
    # would give NaN in the softmax, and NaN times a zero gradient is still NaN.
    mask = torch.eye(total, dtype=torch.bool, device=device).repeat(half, 1, 1, 1)
    for i, (p, c, r) in enumerate(spans):
        chosen_end, rejected_start = p + c, p + c + 1
        end = rejected_start + r
        ids[i, :chosen_end] = input_ids[i, :chosen_end]
        ids[i, p + c] = input_ids[i, p - 1]  # the prompt's last token again, to predict the rejected answer's first
        ids[i, rejected_start:end] = input_ids[half + i, p:p + r]
        pos[i, :chosen_end] = torch.arange(chosen_end, device=device)
        pos[i, chosen_end:end] = torch.arange(p - 1, p + r, device=device)
        labels[i, p - 1:chosen_end - 1] = input_ids[i, p:chosen_end]
        labels[i, chosen_end:end - 1] = input_ids[half + i, p:p + r]
        causal = torch.ones(end, end, dtype=torch.bool, device=device).tril()
        causal[chosen_end:, p - 1:chosen_end] = False  # the rejected part never sees the chosen one ...
        mask[i, 0, :end, :end] = causal  # ... nor the first copy of the prompt's last token
    return Packed(ids, pos, mask, labels, tuple(spans), (rows, width))


def unpack(packed: Packed, values: torch.Tensor | None) -> torch.Tensor | None:
    """Per-token values of the packed rows (``(B, T)``, as the fused LM head returns them with
    ``shift_labels``) in TRL's layout ``(2B, L - 1)``: position ``t`` of a row holds the value for the
    token at ``t + 1``, zero where that token is not a completion token."""
    if values is None:
        return None
    rows, width = packed.shape
    half = rows // 2
    out = values.new_zeros((rows, width - 1) + tuple(values.shape[2:]))
    for i, (p, c, r) in enumerate(packed.spans):
        out[i, p - 1:p + c - 1] = values[i, p - 1:p + c - 1]
        out[half + i, p - 1:p + r - 1] = values[i, p + c:p + c + r]
    return out
