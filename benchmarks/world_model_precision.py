"""Training-step time of the small PointAction world model's three stages (light codec, DiT stage 1,
DiT stage 2 with LoRA) in float32 and with bfloat16 products (WorldModelConfig.codec_train_dtype,
dit_train_dtype), one thread, the two interleaved in one process so that the machine's speed cancels
out of the ratio, which is what to compare. Prints whether this CPU has oneDNN's bfloat16 kernels,
and so what the small budget's "auto" picks.

    .venv/bin/python benchmarks/world_model_precision.py [--steps 10] [--rounds 2]

Clips are random at the small ablation's shapes (49 frames of 64 x 64, one fixed camera): the cost of
a step does not depend on the values.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STAGES = (("codec", "codec_s"), ("stage 1", "rgb_s"), ("stage 2", "joint_s"))  # name, PointWorldModel.fit's timing


def random_clips(n: int, seed: int = 0):
    """(rgb, xyz, cam2world) for n clips seen by one camera at the origin looking down +z."""
    import numpy as np

    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (n, 49, 64, 64, 3), dtype=np.uint8)
    u, v = np.meshgrid(np.linspace(-0.5, 0.5, 64), np.linspace(-0.5, 0.5, 64))
    rays = np.stack([u, v, np.ones_like(u)], -1)
    xyz = (rays * rng.uniform(0.5, 10.0, (n, 49, 64, 64, 1))).astype(np.float32)
    return rgb, xyz, np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))


def stage_seconds(dtype: str, steps: int, clips, seed: int = 0) -> dict[str, float]:
    """Seconds a step of each stage, from PointWorldModel.fit's own timings (each stage's timer also
    covers what it does once before its loop, small beside `steps` steps)."""
    import torch

    from methods.pointaction.budgets import BUDGETS
    from methods.pointaction.world_model import PointWorldModel

    cfg = replace(BUDGETS["small"].world, codec_train_dtype=dtype, dit_train_dtype=dtype, codec_steps=steps,
                  rgb_steps=steps, joint_steps=steps)
    torch.manual_seed(seed)
    wm = PointWorldModel(cfg)
    rgb, xyz, cam2world = clips
    out = wm.fit(rgb, xyz, ["pick up the cube"] * len(rgb), seed=seed, log=lambda *_: None, cam2world=cam2world)
    return {name: out[key] / steps for name, key in STAGES}


def main() -> None:
    import warnings

    import numpy as np
    import torch

    from methods.common.low_precision import bf16_kernels, resolve_precision

    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--clips", type=int, default=8)
    a = ap.parse_args()
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", message=".*without oneDNN bfloat16 kernels")  # what this measures
    print(json.dumps({"cpu_capability": torch.backends.cpu.get_cpu_capability(), "bf16_kernels": bf16_kernels(),
                      "auto": resolve_precision("auto")}), flush=True)
    clips = random_clips(a.clips)
    ms = {d: {name: [] for name, _ in STAGES} for d in ("float32", "bfloat16")}
    for _ in range(a.rounds):
        for dtype in ms:
            for name, s in stage_seconds(dtype, a.steps, clips).items():
                ms[dtype][name].append(s)
    for name, _ in STAGES:
        f32, b16 = (1000 * float(np.median(ms[d][name])) for d in ("float32", "bfloat16"))
        print(json.dumps({"stage": name, "float32_ms": round(f32, 1), "bfloat16_ms": round(b16, 1),
                          "speedup": round(f32 / b16, 2)}), flush=True)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
