"""Checkpoints and size presets shared by every model: safetensors weights beside a JSON config
(never pickle), and loading that names each tensor that does not fit the config."""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import TypeVar

from torch import nn

C = TypeVar("C")


def preset(cls: type[C], presets: dict[str, dict], model: str, **overrides) -> C:
    """A config of size `model` ("tiny" | "small" | "paper") with overrides on top."""
    if model not in presets:
        raise ValueError(f"unknown {cls.__name__} size {model!r}; choose one of {sorted(presets)}")
    return replace(cls(model=model, **presets[model]), **overrides)


def save_checkpoint(module: nn.Module, cfg, directory: Path, stem: str) -> None:
    from safetensors.torch import save_file

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    # Host copies: a module trained on a GPU saves the same file a CPU-trained one does.
    save_file({k: v.cpu().contiguous() for k, v in module.state_dict().items()}, str(directory / f"{stem}.safetensors"))
    (directory / f"{stem}_config.json").write_text(json.dumps(asdict(cfg), indent=2))


def read_config(directory: Path, stem: str, cfg_cls: type[C]) -> C:
    return cfg_cls(**json.loads((Path(directory) / f"{stem}_config.json").read_text()))


def load_weights(module: nn.Module, directory: Path, stem: str) -> None:
    """Load `stem.safetensors` into `module`, refusing (with every difference named) a mismatch."""
    from safetensors.torch import load_file

    directory = Path(directory)
    state = load_file(str(directory / f"{stem}.safetensors"))
    expected = module.state_dict()
    problems = [f"{k}: checkpoint {tuple(state[k].shape)} vs config {tuple(v.shape)}"
                for k, v in expected.items() if k in state and state[k].shape != v.shape]
    problems += [f"missing {m}" for m in sorted(set(expected) - set(state))]
    problems += [f"unexpected {e}" for e in sorted(set(state) - set(expected))]
    if problems:
        raise ValueError(f"{directory}: checkpoint does not match its config: " + "; ".join(problems))
    module.load_state_dict(state)
