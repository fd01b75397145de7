"""The robot segmenter on real simulator frames: the learned stand-in for SAM 3 learns the mask."""

import numpy as np
import pytest
import torch

from harness.core.errors import HarnessError
from methods.pointaction.segmenter import (LearnedSegmenter, OracleSegmenter, SAM3Segmenter, SegmenterConfig,
                                           mask_iou)


@pytest.fixture(scope="module")
def frames():
    """Frames and ground-truth robot masks of expert episodes (train: 2 seeds, held out: 1)."""
    from harness.catalog import TASKS
    from harness.core.registry import import_target
    from tasks.base import TaskOptions

    cls = TASKS.get("robosuite/Lift")
    task = cls(TaskOptions(render=True, image_size=(64, 64)))
    out = {}
    for split, seeds in (("train", [0, 1]), ("test", [7])):
        rgb, masks = [], []
        for seed in seeds:
            obs = task.reset(seed)
            pol = import_target(cls.expert, "e")(cls, task.spec, seed, **cls.expert_args)
            pol.reset(obs)
            for _ in range(30):
                rgb.append(obs.rgb)
                masks.append(obs.robot_mask)
                obs = task.step(pol.act(obs).actions[0]).obs
        out[split] = (np.stack(rgb), np.stack(masks))
    task.close()
    return out


def test_learned_segmenter_learns_the_robot_mask(frames, tmp_path):
    torch.manual_seed(0)
    seg = LearnedSegmenter(SegmenterConfig())
    rgb, masks = frames["train"]
    test_rgb, test_masks = frames["test"]
    before = mask_iou(seg.segment(test_rgb), test_masks)
    losses = seg.fit(rgb, masks, steps=150)
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])
    after = mask_iou(seg.segment(test_rgb), test_masks)
    assert after > 0.6 and after > before + 0.2, f"held-out IoU {before:.2f} -> {after:.2f}"
    seg.save(tmp_path / "seg")
    again = LearnedSegmenter.load(tmp_path / "seg")
    assert np.array_equal(again.segment(test_rgb), seg.segment(test_rgb))
    assert "stand-in for SAM 3" in seg.name


def test_oracle_and_sam3_adapter():
    m = np.zeros((2, 8, 8), bool)
    m[:, 2:4] = True
    assert OracleSegmenter(m).segment(np.zeros((2, 8, 8, 3), np.uint8)) is not None
    with pytest.raises(ValueError, match="oracle has masks"):
        OracleSegmenter(m).segment(np.zeros((3, 8, 8, 3), np.uint8))
    with pytest.raises(HarnessError, match="SAM 3"):
        SAM3Segmenter()
    with pytest.raises(ValueError, match="divisible"):
        LearnedSegmenter().segment(np.zeros((1, 30, 30, 3), np.uint8))
