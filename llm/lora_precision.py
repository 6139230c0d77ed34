"""LoRA's correction added in fp32 under bf16 (or fp16) autocast: ``training.lora_sum_fp32``.

Under autocast a LoRA layer's base output comes out of its matmul in bf16, and PEFT adds the adapter's
correction ``B A x * scaling`` to it and returns the sum in that dtype. bf16 keeps 8 bits of mantissa, so
a correction below half a bf16 step of the base output (about 1/512 of it) is rounded away: what a
trained adapter adds partly vanishes from the forward pass while its gradient still flows. Measured on
SmolLM2-135M (``benchmarks/policy_forward.py --adapter``, docs/bench_llm.md "Precision"): a trained DPO
adapter moves the pairs' margins under plain bf16 autocast by 0.741 of what it moves them in fp32, and
by 0.987 with the sums in fp32, for 1.05x the step time.

``keep_lora_sums_fp32`` makes each LoRA layer's base layer return fp32 while autocast is on, so PEFT adds
the correction (computed in bf16, at its own precision) in fp32; the next matmul casts its input back to
bf16 as autocast does. Outside autocast (fp32 training, generation) nothing changes. The cost: those
outputs take twice the memory while they live (the residual stream stays fp32 under autocast either way).
"""

from __future__ import annotations

import torch


def _fp32_under_autocast(module, inputs, output):
    if isinstance(output, torch.Tensor) and output.dtype in (torch.bfloat16, torch.float16) \
            and torch.is_autocast_enabled(output.device.type):
        return output.float()
    return output


def keep_lora_sums_fp32(model) -> list:
    """Hook every LoRA layer's base layer in ``model`` (a PEFT model) to return fp32 under autocast;
    returns the hooks' handles (``handle.remove()`` undoes one)."""
    from peft.tuners.lora import LoraLayer

    return [m.get_base_layer().register_forward_hook(_fp32_under_autocast)
            for m in model.modules() if isinstance(m, LoraLayer)]
