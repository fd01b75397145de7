"""bf16_matmuls: linear and convolution layers multiply in bfloat16 inside the block, float32 outside."""

import warnings

import pytest
import torch
from torch import nn

from methods.common.low_precision import bf16_matmuls


def _net():
    torch.manual_seed(0)
    return nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.GroupNorm(1, 8), nn.Flatten(1),
                         nn.Linear(8 * 6 * 6, 5), nn.LayerNorm(5))


def test_layers_multiply_in_bfloat16_inside_and_float32_outside():
    net, x = _net(), torch.randn(4, 3, 6, 6)
    before = net(x)
    with bf16_matmuls(net):
        low = net(x)
        lin = net[3]
        h = torch.randn(2, lin.in_features)
        expect = nn.functional.linear(h.bfloat16(), lin.weight.bfloat16(), lin.bias.bfloat16()).float()
        assert torch.equal(lin(h), expect)  # the product of bfloat16 inputs, returned as float32
        assert not torch.equal(lin(h), nn.functional.linear(h, lin.weight, lin.bias))
    assert low.dtype == torch.float32 and not torch.equal(low, before)
    assert torch.allclose(low, before, atol=0.1)  # bfloat16 rounding, not another function
    assert torch.equal(net(x), before)  # the float32 forwards are back, bit for bit
    assert all("forward" not in m.__dict__ for m in net.modules())


def test_gradients_reach_the_float32_weights_and_the_forwards_return_after_an_error():
    net, x = _net(), torch.randn(4, 3, 6, 6)
    with bf16_matmuls(net):
        net(x).square().sum().backward()
    for p in net.parameters():
        assert p.dtype == torch.float32 and p.grad is not None and p.grad.dtype == torch.float32
    assert net[0].weight.grad.abs().sum() > 0
    with pytest.raises(RuntimeError, match="boom"):
        with bf16_matmuls(net):
            raise RuntimeError("boom")
    assert all("forward" not in m.__dict__ for m in net.modules())


def test_disabled_or_already_replaced_forwards_are_left_alone():
    net, x = _net(), torch.randn(4, 3, 6, 6)
    before = net(x)
    with bf16_matmuls(net, enabled=False):
        assert torch.equal(net(x), before)
    own = net[3].forward = lambda h: torch.zeros(h.shape[0], 5)  # someone else's instance-level forward
    with bf16_matmuls(net):
        assert net[3].forward is own
    assert net[3].forward is own


@pytest.mark.parametrize("kernels, expect", [(True, "bfloat16"), (False, "float32")])
def test_auto_precision_is_bfloat16_only_where_the_cpu_has_its_kernels(monkeypatch, kernels, expect):
    from methods.common import low_precision as lp

    monkeypatch.setattr(lp, "bf16_kernels", lambda: kernels)
    assert lp.resolve_precision("auto") == expect
    assert lp.resolve_precision("float32") == "float32" and lp.resolve_precision("bfloat16") == "bfloat16"
    with pytest.raises(ValueError, match="codec_train_dtype 'bf16'.*auto"):
        lp.resolve_precision("bf16", "codec_train_dtype")


def test_bfloat16_by_name_on_a_cpu_without_its_kernels_warns(monkeypatch):
    from methods.common import low_precision as lp

    net = _net()
    monkeypatch.setattr(lp, "bf16_kernels", lambda: False)
    with pytest.warns(RuntimeWarning, match="without oneDNN bfloat16 kernels"), bf16_matmuls(net):
        pass
    monkeypatch.setattr(lp, "bf16_kernels", lambda: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with bf16_matmuls(net):
            pass
        with bf16_matmuls(net, enabled=False):
            pass


@pytest.mark.parametrize("kernels", [True, False])
def test_the_small_budget_resolves_auto_before_its_parts_are_keyed(monkeypatch, kernels):
    from dataclasses import replace

    from methods.common import low_precision as lp
    from methods.pointaction.budgets import BUDGETS

    monkeypatch.setattr(lp, "bf16_kernels", lambda: kernels)
    budget = BUDGETS["small"]
    assert budget.precision == "auto"  # the budget does say "auto"
    out = budget.for_this_machine()
    want = "bfloat16" if kernels else "float32"
    got = (out.precision, out.decoder.train_dtype, out.world.codec_train_dtype, out.world.dit_train_dtype)
    assert got == (want,) * 4
    # nothing else changes (with the kernels, the parts are keyed as version 13's were: "bfloat16")
    assert replace(out.decoder, train_dtype=budget.decoder.train_dtype) == budget.decoder
    assert replace(out.world, codec_train_dtype="float32", dit_train_dtype="float32") == budget.world
