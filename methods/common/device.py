"""Which torch device a method's parts train and run on.

The CPU profiles run on the CPU; the paper profile is a GPU's job. A run picks the device through the
environment (`POINTACTION_DEVICE`: "cpu", the default, "cuda", "cuda:N" or "auto"), not through the
method's config: like the CPU a run is on, the device changes results only by rounding, so it is not
part of what a unit is (its id), as lm-evaluation-harness's --device is not. It is recorded instead:
in the run manifest's provenance (the variable, the GPUs) and in each part's made_from.json, and a part
built on a GPU has its own cache key.

Random draws stay on CPU generators and are moved to the device afterwards, so a seed draws the same
numbers on every device and the CPU path is the one it always was.
"""

from __future__ import annotations

import os

import torch

ENV = "POINTACTION_DEVICE"


def resolve_device(name: str | None = None) -> torch.device:
    """`name` (default: $POINTACTION_DEVICE, else "cpu") -> a torch.device that exists here. "auto" is
    the first CUDA device where there is one, else the CPU."""
    raw = os.environ.get(ENV, "cpu") if name is None else name
    text = raw.strip().lower()
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(text)
    except RuntimeError:
        device = None
    if device is None or device.type not in ("cpu", "cuda"):
        raise ValueError(f"{ENV}={raw!r}: give 'cpu', 'cuda', 'cuda:N' or 'auto'")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"{ENV}={raw!r}, but this torch ({torch.__version__}) sees no CUDA device; "
                             f"unset {ENV} (the CPU) or install a CUDA build of torch")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f"{ENV}={raw!r}: only {torch.cuda.device_count()} CUDA device(s) here "
                             f"(cuda:0 .. cuda:{torch.cuda.device_count() - 1})")
    return device


def device_name(device: torch.device) -> str:
    """What a manifest or made_from.json says of the device: "cpu", or "cuda:N (<its name>)"."""
    if device.type != "cuda":
        return "cpu"
    index = device.index if device.index is not None else torch.cuda.current_device()
    return f"cuda:{index} ({torch.cuda.get_device_name(index)})"
