"""`harness preview-regimes`: one picture per task, `id` beside `ood-env` for the same seed, saved
under a run folder's artifacts/regimes/ (a quick look at what the OOD-Env regime changes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def preview_regimes(task_names: list[str], out_dir: Path, seed: int = 100000, size: int = 128) -> list[Path]:
    import cv2

    from harness.catalog import TASKS
    from tasks.base import TaskOptions

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name in task_names:
        cls = TASKS.get(name)
        if "ood-env" not in cls.regimes:
            continue
        frames = []
        for regime in ("id", "ood-env"):
            task = cls(TaskOptions(render=True, regime=regime, image_size=(size, size)))
            frames.append(task.reset(seed).rgb)
            task.close()
        path = out_dir / f"{name.replace('/', '__')}_seed{seed}_id_vs_ood-env.png"
        cv2.imwrite(str(path), np.concatenate(frames, axis=1)[..., ::-1])
        written.append(path)
    return written
