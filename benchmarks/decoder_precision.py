"""Training-step time of the small PointAction decoders in float32 and with bfloat16 products
(DecoderConfig.train_dtype, methods/common/low_precision.py), one thread, the two interleaved in one
process so that the machine's speed cancels out of the ratio, which is what to compare (medians of the
steps).

    .venv/bin/python benchmarks/decoder_precision.py [--steps 30] [--rounds 2] [--inputs robot rgb ...]

Inputs are random at the small ablation's shapes (8 examples x 2 noise draws, 49 frames, 32 points, RGB at
32 px): the cost of a step does not depend on the values.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def step_times(inputs: tuple[str, ...], dtype: str, steps: int, seed: int = 0) -> list[float]:
    """Seconds of each of `steps` train_decoder steps after the first (which warms oneDNN's kernels up)."""
    import numpy as np
    import torch

    sys.path.insert(0, str(ROOT))
    import methods.pointaction.decoder as dec
    from methods.pointaction.budgets import BUDGETS

    budget = BUDGETS["small"]
    cfg = replace(budget.decoder, inputs=inputs, action_dim=7, state_dim=16, chunk=49, train_dtype=dtype)
    rng = np.random.default_rng(seed)
    n = 4 * budget.decoder_batch
    data = {"actions": rng.normal(size=(n, 49, 7)), "state": rng.normal(size=(n, 16))}
    for k in inputs:
        data[k] = rng.uniform(-1, 1, (n, 49, 3, 32, 32)) if k == "rgb" else rng.normal(size=(n, 49, cfg.n_points, 3))
    data = {k: v.astype(np.float32) for k, v in data.items()}
    torch.manual_seed(seed)
    model = dec.PointActionDecoder(cfg)
    # A step runs from one call of training_loss to the next (forward, backward, update, EMA): the
    # timestamps of those calls, from train_decoder itself, rather than a copy of its loop here.
    stamps, loss_fn = [], dec.training_loss

    def stamped(*args):
        stamps.append(time.perf_counter())
        return loss_fn(*args)

    dec.training_loss = stamped
    try:
        dec.train_decoder(model, data, steps + 2, budget.decoder_batch, seed)
    finally:
        dec.training_loss = loss_fn
    return [b - a for a, b in zip(stamps[1:], stamps[2:])]


def main() -> None:
    import numpy as np
    import torch

    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--inputs", nargs="+", default=["robot", "rgb", "scene", "robot+scene", "rgb+robot"])
    a = ap.parse_args()
    torch.set_num_threads(1)
    for name in a.inputs:
        inputs = tuple(name.split("+"))
        ms = {"float32": [], "bfloat16": []}
        for _ in range(a.rounds):
            for dtype in ms:
                ms[dtype] += step_times(inputs, dtype, a.steps)
        f32, b16 = (1000 * float(np.median(ms[d])) for d in ("float32", "bfloat16"))
        print(json.dumps({"inputs": name, "float32_ms": round(f32, 1), "bfloat16_ms": round(b16, 1),
                          "speedup": round(f32 / b16, 2)}), flush=True)


if __name__ == "__main__":
    main()
