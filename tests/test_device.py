"""The device a method's parts run on ($POINTACTION_DEVICE) and the prepared paper-size GPU check."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
import torch

from methods.common.device import ENV, resolve_device

ROOT = Path(__file__).resolve().parent.parent


def test_device_defaults_to_the_cpu_and_auto_picks_what_exists(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    assert resolve_device() == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    monkeypatch.setenv(ENV, " CPU ")
    assert resolve_device() == torch.device("cpu")


@pytest.mark.parametrize("bad", ["tpu", "gpu", "cuda:x", "mps"])
def test_unknown_device_names_the_variable_and_the_choices(monkeypatch, bad):
    monkeypatch.setenv(ENV, bad)
    with pytest.raises(ValueError, match=rf"{ENV}=.*'cpu', 'cuda', 'cuda:N' or 'auto'"):
        resolve_device()


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA device")
def test_cuda_without_a_cuda_device_says_how_to_fix_it():
    with pytest.raises(ValueError, match=rf"sees no CUDA device; unset {ENV}"):
        resolve_device("cuda")


def _check_module():
    spec = importlib.util.spec_from_file_location("paper_gpu_check", ROOT / "benchmarks" / "paper_gpu_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_paper_gpu_check_runs_every_part_at_the_tiny_size_on_the_cpu(tmp_path):
    """The check a GPU session runs at --size paper, through the same code at the tiny size: every part
    builds, trains its steps and infers, and the report is written after each part."""
    out = tmp_path / "report.json"
    report = _check_module().main(["--size", "tiny", "--device", "cpu", "--steps", "1", "--out", str(out)])
    assert json.loads(out.read_text()) == report
    parts = report["parts"]
    assert set(parts) == {"decoder", "codec", "segmenter", "depth", "world", "pretrained", "dit"}
    failed = {k: v.get("error") for k, v in parts.items() if not v["ok"]}
    assert not failed, failed
    assert parts["decoder"]["sample_shape"] == [1, 49, 10] and parts["decoder"]["finite"]
    assert parts["codec"]["decoded_shape"] == [1, 3, 49, 64, 64]
    assert parts["dit"]["finite"] and parts["dit"]["lora_params_m"] > 0
    assert all(v["train_step_s"] > 0 for k, v in parts.items() if k in ("decoder", "codec", "segmenter", "depth"))
    for whole in ("world", "pretrained"):  # fit then generate, through the method's world model
        assert parts[whole]["first_frame_kept"] and parts[whole]["finite"] and parts[whole]["frames"] == [9, 32, 32, 3]


def test_paper_gpu_check_records_a_failing_part_and_goes_on(tmp_path, monkeypatch):
    mod = _check_module()

    def broken(*_):
        raise RuntimeError("CUDA out of memory (simulated)")

    monkeypatch.setattr(mod, "check_segmenter", broken)
    report = mod.main(["--size", "tiny", "--device", "cpu", "--steps", "1", "--parts", "segmenter", "depth"])
    assert report["parts"]["segmenter"]["ok"] is False
    assert "out of memory" in report["parts"]["segmenter"]["error"]
    assert report["parts"]["depth"]["ok"] is True
