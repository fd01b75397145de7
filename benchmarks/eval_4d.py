"""How good are PointAction's predicted rollouts? Chamfer-L1, AbsRel and delta accuracy of the generated
XYZ and PSNR / SSIM of the generated RGB against the ground truth of held-out expert episodes (test
seeds, never trained on), next to the persistence baseline that predicts the first frame (pointmap and
image) for every future frame. Scored by `harness.metrics4d.score_rollout`, under the results tables'
metric names (psnr, ssim, absrel, delta1, delta2, delta3, chamfer_l1; conventions in
`harness.metrics4d.CONVENTIONS`).

    python benchmarks/eval_4d.py --run results/runs/ablation-small-XXXX --task robosuite/Lift \
        --seeds 100000 10 --out results/4d/ablation-small-lift.json

Scored over the 48 generated frames (frame 0 is the given observation), on every valid pixel (`all`)
and, for Chamfer-L1 and AbsRel, on the robot's pixels alone (`robot`, the ground-truth robot mask),
with 2048 points per frame for Chamfer; depth is metric (no alignment).
The summary also gives each prediction's mean Chamfer-L1 over frames 1-16, 17-32 and 33-48 (where
in the clip it gains or loses on persistence). `--codec-round-trip` also scores the truth passed
through the world model's codec and back, the best its generator could do.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


# Frame spans for the per-frame summary: the clip's first, middle and last 16 generated frames.
FRAME_SPANS = ((0, 16), (16, 32), (32, 48))


def world_model_of(run_dir: Path, task: str) -> tuple[Path, tuple[int, int]]:
    for trained in sorted(Path(run_dir).glob("artifacts/train-*/trained.json")):
        meta = json.loads(trained.read_text())
        parts = json.loads((trained.parent / "components.json").read_text())["parts"]
        if meta["task"] == task and "world" in parts:
            return Path(parts["world"]), tuple(meta["image_size"])
    raise SystemExit(f"{run_dir}: no trained world model for {task!r} (run a suite with a generated variant first)")


def main(argv=None) -> int:
    from harness.catalog import TASKS
    from harness.metrics4d import persistence_baseline, score_frames, summarise_scores
    from methods.pointaction.world_model import PointWorldModel
    from tasks.base import TaskOptions
    from tasks.chunks import expert_chunk

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, help="a run folder with a trained generated variant of --task")
    ap.add_argument("--world", type=Path, help="or a world-model component folder (with --image-size)")
    ap.add_argument("--image-size", nargs=2, type=int, default=[64, 64])
    ap.add_argument("--task", required=True)
    ap.add_argument("--seeds", nargs=2, type=int, default=[100000, 10], metavar=("FIRST", "COUNT"))
    ap.add_argument("--out", type=Path)
    ap.add_argument("--codec-round-trip", action="store_true",
                    help="also score the truth coded and decoded by the world model's codec (generation's ceiling)")
    a = ap.parse_args(argv)

    if (a.run is None) == (a.world is None):
        ap.error("give one of --run or --world")
    wm_dir, size = world_model_of(a.run, a.task) if a.run else (a.world, tuple(a.image_size))
    wm = PointWorldModel.load(wm_dir)
    cls = TASKS.get(a.task)
    task = cls(TaskOptions(render=True, image_size=size, regime=cls.regimes[0]))
    rows, curves = [], {}
    for seed in range(a.seeds[0], a.seeds[0] + a.seeds[1]):
        gt = expert_chunk(task, seed)
        t = time.perf_counter()
        rgb, xyz = wm.generate(gt["rgb"][0], gt["xyz"][0], cls.instruction, len(gt["xyz"]), seed, camera=gt["camera"])
        gen_s = time.perf_counter() - t
        w2c = gt["camera"].world2cam
        row = {"seed": seed, "gen_s": round(gen_s, 3)}
        still_rgb = np.repeat(gt["rgb"][:1], len(gt["rgb"]), axis=0)
        preds = [("model", rgb, xyz), ("persistence", still_rgb, persistence_baseline(gt["xyz"]))]
        if a.codec_round_trip:
            z_rgb, z_xyz = wm.encode(gt["rgb"][None], gt["xyz"][None])
            c_rgb, c_xyz = wm.decode(z_rgb, z_xyz, gt["rgb"][:1], gt["xyz"][:1], camera=gt["camera"])
            preds.append(("codec", c_rgb[0], c_xyz[0]))
        for name, p_rgb, p_xyz in preds:
            # Scored once per frame: the frames are kept for where in the clip the error is (t = 1 ... 48).
            per = score_frames(p_rgb, gt["rgb"], p_xyz, gt["xyz"], w2c, gt["valid"], robot_mask=gt["robot_mask"],
                               seed=seed)
            curves.setdefault(name, []).append([f["chamfer_l1"] for f in per])
            m = summarise_scores(per)
            for k in ("psnr", "ssim", "absrel", "delta1", "delta2", "delta3", "chamfer_l1"):
                row[f"{name}/all/{k}"] = m[k]
            row[f"{name}/robot/chamfer_l1"] = m["chamfer_l1_robot"]
            row[f"{name}/robot/absrel"] = m["absrel_robot"]
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    task.close()
    keys = [k for k in rows[0] if "/" in k]
    summary = {"task": a.task, "run": str(a.run), "world_model": str(wm_dir), "seeds": a.seeds,
               "frames": 49, "image_size": list(size), "mean": {k: float(np.nanmean([r[k] for r in rows])) for k in keys},
               "gen_s_mean": float(np.mean([r["gen_s"] for r in rows])),
               "chamfer_l1_by_frames": {name: {f"{a + 1}-{b}": float(np.nanmean([c[a:b] for c in cs]))
                                               for a, b in FRAME_SPANS} for name, cs in curves.items()},
               "episodes": rows,
               "note": "world model: " + PointWorldModel.name}
    text = json.dumps(summary, indent=2)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")
    for k in keys:
        print(f"{k:40s} {summary['mean'][k]:.4f}")
    for name, spans in summary["chamfer_l1_by_frames"].items():
        print(f"{name:12s} Chamfer-L1 by frames: " + ", ".join(f"{k} {v:.4f}" for k, v in spans.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
