"""Provenance for run manifests: code version, packages, platform, command line."""

from __future__ import annotations

import os
import platform
import socket
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

PACKAGES = ("pointaction-bench", "torch", "numpy", "mujoco", "robosuite", "mani-skill", "sapien",
            "gymnasium", "pandas", "pyarrow", "diffusers", "peft", "ray", "rerun-sdk")
REPO = Path(__file__).resolve().parent.parent


def git_state() -> dict:
    def git(*args: str) -> str | None:
        try:
            return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True,
                                  timeout=10, check=True).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None

    sha = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"sha": sha, "dirty": bool(status) if status is not None else None}


def package_versions() -> dict:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def cpu_info() -> dict:
    """The CPU's model and what PyTorch makes of it. Training speed, and which precision a budget's
    "auto" trains in (methods/common/low_precision.py), depend on them."""
    out: dict = {"model": None}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                out["model"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        out["model"] = platform.processor() or None
    try:
        import torch

        from methods.common.low_precision import bf16_kernels
    except ImportError:
        return out
    out["torch_capability"] = torch.backends.cpu.get_cpu_capability()
    out["bf16_kernels"] = bf16_kernels()
    return out


def gpu_info() -> list[str]:
    """The CUDA devices torch sees (their names); none on a CPU build."""
    import torch

    if not torch.cuda.is_available():
        return []
    return [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())]


def determinism() -> dict:
    """The settings that decide whether a rerun gives the same numbers (docs/reliability.md): on CPU a run
    is bit-identical at a fixed thread count; on a GPU, atomics in cuDNN / cuBLAS kernels, TF32 matmuls
    and autotuned algorithms can change the last digits unless these say otherwise."""
    import torch

    out = {"torch_threads": torch.get_num_threads(),
           "deterministic_algorithms": torch.are_deterministic_algorithms_enabled(),
           "cudnn_deterministic": bool(torch.backends.cudnn.deterministic),
           "cudnn_benchmark": bool(torch.backends.cudnn.benchmark)}
    if torch.cuda.is_available():
        out.update(cuda=torch.version.cuda, cudnn=torch.backends.cudnn.version(),
                   tf32_matmul=bool(torch.backends.cuda.matmul.allow_tf32),
                   tf32_cudnn=bool(torch.backends.cudnn.allow_tf32))
    return out


def collect() -> dict:
    return {
        "git": git_state(),
        "packages": package_versions(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "cpu": cpu_info(),
        "gpus": gpu_info(),
        "determinism": determinism(),
        "host": socket.gethostname(),
        "env": {k: os.environ[k] for k in ("MUJOCO_GL", "OMP_NUM_THREADS", "LP_NUM_THREADS", "CUDA_VISIBLE_DEVICES",
                                           "POINTACTION_DEVICE", "CUBLAS_WORKSPACE_CONFIG", "PYTHONHASHSEED")
                if k in os.environ},
    }


def invocation(argv: list[str] | None = None) -> dict:
    return {"argv": list(sys.argv if argv is None else argv), "cwd": os.getcwd(), "time": time.time(),
            "pid": os.getpid(), "git": git_state()}
