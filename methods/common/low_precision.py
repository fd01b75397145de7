"""Training with bfloat16 matrix products on CPU, everything else in float32.

Inside `bf16_matmuls(model)`, the model's linear and convolution layers multiply in bfloat16 (their
float32 weights are cast per call, so the optimiser still updates float32 masters) and return float32;
attention, norms, softmax and losses stay float32. Why not `torch.autocast`: on CPU it also runs
scaled-dot-product attention in bfloat16, whose backward there is several times slower than in float32
(the small decoder: attention backward 5.5 -> 32 ms a step), which cancels the matmuls' gain.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import nn

_LAYERS = (nn.Linear, nn.Conv1d, nn.Conv2d, nn.Conv3d)


def _linear_bf16(self: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    bias = None if self.bias is None else self.bias.bfloat16()
    return nn.functional.linear(x.bfloat16(), self.weight.bfloat16(), bias).float()


def _conv_bf16(self: nn.Conv1d | nn.Conv2d | nn.Conv3d, x: torch.Tensor) -> torch.Tensor:
    bias = None if self.bias is None else self.bias.bfloat16()
    return self._conv_forward(x.bfloat16(), self.weight.bfloat16(), bias).float()


@contextlib.contextmanager
def bf16_matmuls(model: nn.Module, enabled: bool = True) -> Iterator[None]:
    """Within the block, `model`'s nn.Linear / nn.Conv{1,2,3}d layers (subclasses included) compute in
    bfloat16. Layers whose forward is already replaced on the instance are left alone. The original
    forwards come back on exit, also on error, so a model saved or sampled afterwards is plain float32."""
    patched = []
    if enabled:
        for mod in model.modules():
            if isinstance(mod, _LAYERS) and "forward" not in mod.__dict__:
                fn = _linear_bf16 if isinstance(mod, nn.Linear) else _conv_bf16
                mod.forward = fn.__get__(mod)
                patched.append(mod)
    try:
        yield
    finally:
        for mod in patched:
            del mod.forward
