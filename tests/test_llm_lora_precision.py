"""llm.lora_precision: LoRA's correction added in fp32 under bf16 autocast (training.lora_sum_fp32)."""

from __future__ import annotations

import pytest

import llm_helpers  # noqa: F401  (sets the offline environment)

torch = pytest.importorskip("torch")
peft = pytest.importorskip("peft")

from llm.lora_precision import keep_lora_sums_fp32  # noqa: E402


class Net(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(16, 16, bias=False)

    def forward(self, x):
        return self.lin(x)


def small_correction_model():
    """One LoRA layer whose base output is 100 (for an input of ones) and whose trained correction is
    0.16: below half a bf16 step of the base output (a step is 0.5 there), so plain autocast rounds it away."""
    torch.manual_seed(0)
    net = Net()
    with torch.no_grad():
        net.lin.weight.copy_(torch.eye(16) * 100.0)
    model = peft.get_peft_model(net, peft.LoraConfig(r=2, lora_alpha=2, target_modules=["lin"], lora_dropout=0.0))
    layer = model.base_model.model.lin
    with torch.no_grad():
        layer.lora_A["default"].weight.fill_(0.25)
        layer.lora_B["default"].weight.fill_(0.02)  # correction: 0.02 * 2 * 0.25 * sum(x) = 0.01 * sum(x)
    return model


def test_plain_autocast_rounds_the_correction_away_and_fp32_sums_keep_it():
    model = small_correction_model()
    x = torch.ones(1, 16)  # base output 100 per entry, correction 0.16
    with torch.no_grad():
        exact = model(x)
        with model.disable_adapter():
            base = model(x)
        true = exact - base
        assert torch.allclose(true, torch.full_like(true, 0.16), atol=1e-4)  # fp32: a step at 100 is 8e-6
        with torch.autocast("cpu", dtype=torch.bfloat16):
            plain = model(x)
            with model.disable_adapter():
                plain_base = model(x)
        assert plain.dtype == torch.bfloat16
        plain_effect = (plain.float() - plain_base.float())
        assert plain_effect.abs().max() == 0  # the correction lost: 100.16 is 100 in bf16

        handles = keep_lora_sums_fp32(model)
        assert len(handles) == 1
        with torch.autocast("cpu", dtype=torch.bfloat16):
            kept = model(x)
            with model.disable_adapter():
                kept_base = model(x)
        assert kept.dtype == torch.float32
        assert torch.allclose(kept - kept_base, true, rtol=1e-2)  # the correction at bf16's own precision
        assert torch.equal(model(x), exact)  # outside autocast: nothing changes
        for h in handles:
            h.remove()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            assert model(x).dtype == torch.bfloat16  # removed: plain autocast again


def test_the_gradient_reaches_the_adapter_through_the_fp32_sum():
    model = small_correction_model()
    keep_lora_sums_fp32(model)
    x = torch.randn(4, 16)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        model(x).sum().backward()
    layer = model.base_model.model.lin
    assert layer.lora_B["default"].weight.grad is not None and layer.lora_B["default"].weight.grad.abs().sum() > 0
    assert layer.base_layer.weight.grad is None  # frozen, as LoRA leaves it
