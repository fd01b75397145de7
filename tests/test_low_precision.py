"""bf16_matmuls: linear and convolution layers multiply in bfloat16 inside the block, float32 outside."""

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
