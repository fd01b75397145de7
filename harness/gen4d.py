"""Evaluating one world-model unit (the `gen4d` suite): the method generates a rollout from the first
frame of a recorded held-out episode and its instruction, and the rollout is scored against the
recording (harness/metrics4d.py). The recording is the scripted expert's run from the unit's seed
(a test seed: never trained on), rendered in the unit's regime, so an `ood-env` unit generates from
a scene whose appearance no training clip had.

Each record also carries the scores of a blank rollout (mid-grey frames, every point at the scene's
centre: `<metric>_blank`), what a collapsed world model scores on the same episode; `harness check`
uses it as the floor a reference must beat to guard against a collapse (harness/check.py).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from harness.core.api import PAPER_FRAMES, Observation, Rollout4D
from harness.units import EvalUnit

# Where a run keeps each unit's I3D features (FVD is a distance between sets: computed per cell, fvd_cells).
I3D_DIR = "artifacts/i3d"
# What a record's `metrics` hold beyond the model's own scores: the same metrics of a blank rollout.
BLANK_FLOORED = ("psnr", "ssim", "absrel", "chamfer_l1")
BLANK_GREY = 128


def first_observation(truth: dict, instruction: str) -> Observation:
    """What the world model is given: the recording's first frame (RGB, its pointmap, mask, camera,
    proprioception). A model that generates its own first XYZ (the paper's input) does not read xyz."""
    from harness.metrics4d import depth_from_xyz

    cam = truth["camera"]
    depth = np.where(truth["valid"][0], depth_from_xyz(np.nan_to_num(truth["xyz"][0]), cam.world2cam), 0.0)
    return Observation(proprio=np.asarray(truth["state"][0], np.float32), instruction=instruction,
                       rgb=truth["rgb"][0], depth=depth.astype(np.float32),
                       xyz=truth["xyz"][0], robot_mask=truth["robot_mask"][0], camera=cam)


def check_rollout(roll: Rollout4D, truth: dict, who: str) -> None:
    """A generated rollout must have the recording's frames and size; name what is wrong."""
    if not isinstance(roll, Rollout4D):
        raise TypeError(f"{who}: world_model().generate returned {type(roll).__name__}, not a Rollout4D")
    want = truth["rgb"].shape
    rgb = np.asarray(roll.rgb)
    if rgb.shape != want or rgb.dtype != np.uint8:
        raise ValueError(f"{who}: generated rgb has shape {rgb.shape} {rgb.dtype}; the recording is {want} uint8 "
                         "(one frame per recorded frame, frame 0 the given one)")
    if roll.xyz is not None and np.asarray(roll.xyz).shape != truth["xyz"].shape:
        raise ValueError(f"{who}: generated xyz has shape {np.asarray(roll.xyz).shape}; the recording is "
                         f"{truth['xyz'].shape}")


def blank_rollout(truth: dict) -> Rollout4D:
    """Mid-grey frames and every point at the first frame's valid centroid: a collapsed model's output."""
    t0 = truth["xyz"][0][truth["valid"][0]]
    centre = t0.mean(0) if len(t0) else np.zeros(3, np.float32)
    return Rollout4D(rgb=np.full_like(truth["rgb"], BLANK_GREY),
                     xyz=np.broadcast_to(centre.astype(np.float32), truth["xyz"].shape).copy())


def score(roll: Rollout4D, truth: dict, seed: int, align: str = "none") -> dict:
    from harness.metrics4d import score_rollout

    return score_rollout(roll.rgb, truth["rgb"], roll.xyz, truth["xyz"], truth["camera"].world2cam, truth["valid"],
                         robot_mask=truth["robot_mask"], align=align, seed=seed)


def run_world_model_unit(unit: EvalUnit, state) -> dict:
    """One gen4d record: the identity fields, `metrics` (the model's and the blank floor's scores),
    timings. `success` is null: a generation has no success, only scores."""
    from harness.catalog import TASKS
    from harness.episode import _identity
    from tasks.chunks import expert_chunk

    t0 = time.perf_counter()
    method = state.method(unit)
    cls = TASKS.get(unit.task)
    task = state.task(unit.task, unit.regime, True, unit.image_size)
    truth = state.recordings.get((unit.task, unit.regime, unit.seed))
    t = time.perf_counter()
    if truth is None:
        truth = expert_chunk(task, unit.seed, PAPER_FRAMES)
        state.recordings = {(unit.task, unit.regime, unit.seed): truth}  # one at a time: methods share it in turn
    truth_s = time.perf_counter() - t
    who = f"method {unit.method!r} (label {unit.label!r})"
    t = time.perf_counter()
    roll = method.world_model().generate(first_observation(truth, cls.instruction), cls.instruction,
                                         len(truth["rgb"]), unit.seed)
    gen_s = time.perf_counter() - t
    check_rollout(roll, truth, who)
    t = time.perf_counter()
    metrics = {k: v for k, v in score(roll, truth, unit.seed).items() if k != "frames" and _finite(v)}
    blank = score(blank_rollout(truth), truth, unit.seed)
    metrics.update({f"{k}_blank": blank[k] for k in BLANK_FLOORED if k in blank and _finite(blank[k])})
    score_s = time.perf_counter() - t
    if unit.i3d:
        t = time.perf_counter()
        save_i3d_features(unit, state, roll.rgb, truth["rgb"])
        score_s += time.perf_counter() - t
    if unit.record_dir:
        from harness.episode import record_episode

        record_episode(unit, first_observation(truth, cls.instruction), roll, None, None, truth, None)
    return {**_identity(unit), "capability": "world_model", "success": None, "steps": 0,
            "frames": int(len(truth["rgb"])), "has_xyz": roll.xyz is not None, "i3d": bool(unit.i3d), "failure": None,
            "metrics": metrics, "wall_s": round(time.perf_counter() - t0, 4),
            "timings": {"truth_s": round(truth_s, 4), "generate_s": round(gen_s, 4), "score_s": round(score_s, 4)}}


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and bool(np.isfinite(v))


def save_i3d_features(unit: EvalUnit, state, pred_rgb: np.ndarray, truth_rgb: np.ndarray) -> None:
    """The I3D features of the generated and the recorded video (frames 1.., as the other metrics), kept
    beside the run for `fvd_cells`. The model is loaded once per worker."""
    import os

    from harness.metrics4d import i3d_features, load_i3d

    path = unit.i3d["model"]
    if state.i3d[0] != path:
        state.i3d = (path, load_i3d(path))
    model = state.i3d[1]
    feats = i3d_features(model, np.stack([pred_rgb[1:], truth_rgb[1:]]))
    out = Path(unit.i3d["out"])
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".{unit.unit_id}.{os.getpid()}.npz"
    np.savez(tmp, pred=feats[0], truth=feats[1])
    os.replace(tmp, out / f"{unit.unit_id}.npz")  # whole or absent


def fvd_cells(run_dir: Path, records) -> list[dict]:
    """FVD per (method, variant, label, task, regime) of a gen4d run whose units saved I3D features: the
    Frechet distance between the generated and the recorded videos' features (at least 2 episodes)."""
    from harness.metrics4d import frechet_distance

    groups: dict[tuple, list] = {}
    for r in records:
        if not r.get("i3d"):
            continue
        f = Path(run_dir) / I3D_DIR / f"{r['unit_id']}.npz"
        if f.is_file():
            key = tuple(r.get(k) for k in ("method", "variant", "label", "task", "regime"))
            with np.load(f) as z:
                groups.setdefault(key, []).append((z["pred"], z["truth"]))
    out = []
    for (method, variant, label, task, regime), pairs in groups.items():
        if len(pairs) >= 2:
            pred, truth = np.stack([p for p, _ in pairs]), np.stack([t for _, t in pairs])
            out.append({"method": method, "variant": variant, "label": label, "task": task, "regime": regime,
                        "metric": "fvd", "value": frechet_distance(pred, truth), "n": len(pairs)})
    return out
