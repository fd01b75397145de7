"""Training with bfloat16 matrix products on CPU, everything else in float32.

Inside `bf16_matmuls(model)`, the model's linear and convolution layers multiply in bfloat16 (their
float32 weights are cast per call, so the optimiser still updates float32 masters) and return float32;
attention, norms, softmax and losses stay float32. Why not `torch.autocast`: on CPU it also runs
scaled-dot-product attention in bfloat16, whose backward there is several times slower than in float32
(the small decoder: attention backward 5.5 -> 32 ms a step), which cancels the matmuls' gain.

bfloat16 pays only where oneDNN has bfloat16 kernels for the CPU (AVX-512 or AMX). On an AVX2-only
CPU (an AMD EPYC Zen 2 here) it falls back to slow generic code: the small decoders' training step
5.8-8.7x slower than float32, the small codec's 13x (benchmarks/decoder_precision.py and
world_model_precision.py). "auto" (`resolve_precision`) picks bfloat16 only where the kernels exist.
"""

from __future__ import annotations

import contextlib
import functools
import warnings
from collections.abc import Iterator

import torch
from torch import nn

_LAYERS = (nn.Linear, nn.Conv1d, nn.Conv2d, nn.Conv3d)
PRECISIONS = ("float32", "bfloat16", "auto")


@functools.cache
def bf16_kernels() -> bool:
    """Whether oneDNN has bfloat16 kernels for this CPU (what PyTorch's CPU matmuls and convolutions use)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a build without oneDNN, or an op renamed: read the CPU's ISA level
        return torch.backends.cpu.get_cpu_capability() in ("AVX512", "AMX")


def resolve_precision(name: str, field: str = "train_dtype") -> str:
    """A training precision as a config gives it -> the one to train in: "auto" is "bfloat16" where
    the CPU has bfloat16 kernels, else "float32"; the other two are kept as given."""
    if name not in PRECISIONS:
        raise ValueError(f"{field} {name!r}: choose one of {list(PRECISIONS)}")
    if name == "auto":
        return "bfloat16" if bf16_kernels() else "float32"
    return name


def warn_if_slow(name: str, what: str, stacklevel: int = 3) -> None:
    """Say so when bfloat16 was asked for by name on a CPU without its kernels (it runs, much slower)."""
    if name == "bfloat16" and not bf16_kernels():
        warnings.warn(f"{what}: bfloat16 training on a CPU without oneDNN bfloat16 kernels "
                      f"({torch.backends.cpu.get_cpu_capability()}) is several times slower than float32; "
                      "give 'auto' or 'float32'", RuntimeWarning, stacklevel=stacklevel)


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
        warn_if_slow("bfloat16", type(model).__name__, stacklevel=4)  # the caller's `with` line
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
