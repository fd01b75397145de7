"""Issue 35's compute benchmarks: what their fast paths must keep.

- the batched farthest point sampling (methods/common/fps.py) picks what the per-frame loop picks, ties
  included (decoders are trained on those picks);
- harness.metrics4d.chamfer_l1 (a KD-tree each way) equals a brute-force Chamfer-L1;
- the results reader's fast path (harness.results._fast_episodes) gives the cells load_runs' frame gives,
  and any file it does not plainly understand goes to load_runs, whose refusals are unchanged.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import harness.results as results
from harness.metrics4d import chamfer_l1
from methods.common.fps import farthest_point_sample, farthest_point_sample_batch, fps_indices, fps_indices_batch

ROOT = Path(__file__).resolve().parent.parent


# -- farthest point sampling ---------------------------------------------------------------------------
def _loop(clouds, n, starts):
    return np.stack([fps_indices(np.asarray(c, np.float32), n, s) for c, s in zip(clouds, starts)])


def test_batched_fps_picks_the_loops_indices():
    rng = np.random.default_rng(0)
    clouds = [rng.normal(0, 0.1, (int(rng.integers(2, 3000)), 3)).astype(np.float32) for _ in range(12)]
    clouds += [rng.uniform(-1, 1, (2000, 3)).astype(np.float32),  # a volume
               np.column_stack([rng.uniform(-1, 1, (1500, 2)), np.zeros(1500)]).astype(np.float32),  # a plane
               np.repeat(rng.normal(size=(5, 3)), 40, axis=0).astype(np.float32),  # duplicates: ties at 0
               np.zeros((30, 3), np.float32),  # one point 30 times
               (rng.normal(size=(800, 3)) * [1e3, 1e-3, 1.0]).astype(np.float32)]  # very unequal axes
    starts = [int(rng.integers(len(c))) for c in clouds]
    for n in (1, 7, 128):
        np.testing.assert_array_equal(fps_indices_batch(clouds, n, starts), _loop(clouds, n, starts))
    np.testing.assert_array_equal(fps_indices_batch(clouds[:3], 5000, starts[:3], workers=1),
                                  _loop(clouds[:3], 5000, starts[:3]))  # more picks than points


def test_batched_fps_ties_go_to_the_lowest_index():
    """An exact lattice from every start point (equal distances everywhere), and test_decoder's float32
    near-tie (squared distances differ, distances do not)."""
    lattice = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), -1).reshape(-1, 3).astype(np.float32) * 0.25
    starts = list(range(len(lattice)))
    np.testing.assert_array_equal(fps_indices_batch([lattice] * len(starts), 32, starts),
                                  _loop([lattice] * len(starts), 32, starts))
    near_tie = np.array([[0, 0, 0], [-1.6447535753250122, -1.1320359706878662, -0.1152363270521164],
                         [-1.1833715438842773, -0.5539621710777283, 1.5141853094100952]], np.float32)
    near_tie = np.concatenate([near_tie, np.random.default_rng(0).normal(0, 0.01, (50, 3)).astype(np.float32)])
    assert fps_indices_batch([near_tie], 8, [0])[0, 1] == 1
    np.testing.assert_array_equal(fps_indices_batch([near_tie], 8, [0]), _loop([near_tie], 8, [0]))


def test_batched_farthest_point_sample_equals_the_per_frame_one():
    rng = np.random.default_rng(1)
    frames = [rng.normal(0, 0.2, (int(k), 3)) for k in (0, 3, 64, 65, 500, 2500)]
    frames.append(np.concatenate([frames[-1], [[np.nan, 0, 0], [np.inf, 1, 1]]]))  # non-finite rows are dropped
    seeds = [11, 3, 7, 0, 5, 9, 9]
    got = farthest_point_sample_batch(frames, 64, seeds)
    want = np.stack([farthest_point_sample(f, 64, s) for f, s in zip(frames, seeds)])
    np.testing.assert_array_equal(got, want)
    # An (F, P, 3) array, as a clip's frames come.
    clip = rng.normal(0, 0.2, (4, 1000, 3)).astype(np.float32)
    np.testing.assert_array_equal(farthest_point_sample_batch(clip, 32, range(4)),
                                  np.stack([farthest_point_sample(c, 32, s) for c, s in zip(clip, range(4))]))


def test_batched_fps_falls_back_on_clouds_the_grid_cannot_bound():
    cloud = np.random.default_rng(2).normal(size=(300, 3)).astype(np.float32)
    huge = cloud * np.float32(1e16)  # beyond the grid's bound (1e15): the per-frame loop decides
    np.testing.assert_array_equal(fps_indices_batch([cloud, huge], 16, [0, 0]), _loop([cloud, huge], 16, [0, 0]))
    with pytest.raises(ValueError, match="start"):
        fps_indices_batch([cloud], 16, [300])


# -- Chamfer-L1 ------------------------------------------------------------------------------------------
def _brute_chamfer(p, t):
    d = np.sqrt(((np.asarray(p, float)[:, None, :] - np.asarray(t, float)[None]) ** 2).sum(-1))
    return (d.min(1).mean() + d.min(0).mean()) / 2.0


@pytest.mark.parametrize("n,m", [(1, 1), (1, 50), (37, 400), (500, 499)])
def test_chamfer_l1_equals_brute_force(n, m):
    rng = np.random.default_rng(n * 1000 + m)
    p, t = rng.normal(size=(n, 3)), rng.normal(0.1, 1.2, (m, 3))
    assert chamfer_l1(p, t) == pytest.approx(_brute_chamfer(p, t), rel=1e-12, abs=1e-15)
    assert chamfer_l1(t, p) == pytest.approx(chamfer_l1(p, t), rel=1e-12)
    dup = np.concatenate([p, p])  # duplicated and shared points
    assert chamfer_l1(dup, np.concatenate([t, p])) == pytest.approx(_brute_chamfer(dup, np.concatenate([t, p])),
                                                                   rel=1e-12, abs=1e-15)


# -- the results reader's fast path ----------------------------------------------------------------------
MANIFEST = {"suite": "simulation", "suite_version": 1, "profile": "small", "run_id": "r", "created": 1.0}


def _record(i: int, **kw) -> dict:
    rec = {"unit_id": f"u{i:06d}", "method": ["random", "expert", "pointaction"][i % 3],
           "label": ["Random", "Expert", "PointAction"][i % 3], "task": ["maniskill/PushCube", "robosuite/Lift"][i % 2],
           "regime": ["id", "ood-env"][(i // 2) % 2], "seed": 100000 + i, "success": bool(i % 5 < 2),
           "steps": 10 + i % 7,
           "suite": "simulation", "suite_version": 1, "profile": "small", "variant": None if i % 4 else "oracle-4d",
           "timings": {"policy_s": 0.001 * i, "sim_s": 0.5}, "policy_info": {"plans": i % 3}}
    if i % 3 == 2:
        rec["metrics"] = {"action_error": 0.1 + 1e-3 * i, "action_error_hold": (i % 4) if i % 8 else None}
    rec.update(kw)
    return rec


def _folder(root: Path, name: str, lines: list, manifest: dict | None = MANIFEST) -> Path:
    d = root / name
    d.mkdir(parents=True)
    if manifest is not None:
        (d / "manifest.json").write_text(json.dumps(manifest))
    raw = b"".join(x if isinstance(x, bytes) else (json.dumps(x, sort_keys=True) + "\n").encode() for x in lines)
    (d / "episodes.jsonl").write_bytes(raw)
    return d


def _outcome(dirs, fast: bool):
    saved = results._fast_episodes
    if not fast:
        results._fast_episodes = lambda run_dir: None
    try:
        return "cells", results.cells_from_runs(dirs)
    except Exception as e:  # noqa: BLE001 - the outcome compared: the same type and message
        return "error", (type(e).__name__, str(e))
    finally:
        results._fast_episodes = saved


def _same_outcome(dirs) -> str:
    fast, slow = _outcome(dirs, True), _outcome(dirs, False)
    assert fast[0] == slow[0], (fast, slow)
    if fast[0] == "cells":
        pd.testing.assert_frame_equal(fast[1], slow[1], check_exact=True)
    else:
        assert fast[1] == slow[1]
    return fast[0]


@pytest.mark.parametrize("run", ["simulation-small", "ablation-small", "ablation-oracle-small"])
def test_fast_cells_of_committed_runs(run):
    d = ROOT / "results" / run
    assert results._fast_episodes(d) is not None  # read by the fast path, not handed on
    assert _same_outcome([d]) == "cells"


def test_fast_cells_equal_load_runs_cells(tmp_path):
    # Over 1 MB, so pyarrow reads it in several blocks; a metric first seen near the end; ints with gaps.
    recs = [_record(i) for i in range(4000)]
    recs[3900]["metrics"] = {"late_metric": 3, "action_error": 0.25}
    a = _folder(tmp_path, "a", recs)
    assert (a / "episodes.jsonl").stat().st_size > 1 << 20
    b = _folder(tmp_path, "b", [_record(i, suite_version=1, variant="wide") for i in range(40)])
    c = _folder(tmp_path, "c", [{k: v for k, v in _record(i).items() if k not in ("variant", "metrics")}
                                for i in range(30)], manifest=None)
    assert all(results._fast_episodes(d) is not None for d in (a, b, c))
    assert _same_outcome([a]) == "cells"
    assert _same_outcome([a, b, c]) == "cells"
    assert _same_outcome([c, b]) == "cells"


GOOD = [_record(i) for i in range(12)]


def _line(rec) -> bytes:
    return (json.dumps(rec, sort_keys=True) + "\n").encode()


@pytest.mark.parametrize("case,bad", [
    ("torn tail", _line(GOOD[0])[:-20]),
    ("blank line", b"\n"),
    ("spaces line", b"   \n"),
    ("crlf", _line(_record(50))[:-1] + b"\r\n"),
    ("lone cr", _line(_record(50)).replace(b", ", b",\r ", 1)),
    ("two objects", _line(_record(50))[:-1] + b" " + _line(_record(51))),
    ("Inf", _line(_record(50)).replace(b'"sim_s": 0.5', b'"sim_s": Inf')),
    ("-NaN", _line(_record(50)).replace(b'"sim_s": 0.5', b'"sim_s": -NaN')),
    ("Infinity", _line(_record(50)).replace(b'"sim_s": 0.5', b'"sim_s": Infinity')),
    ("NaN metric", _line(_record(50, metrics={"action_error": float("nan")}))),
    ("not utf-8", _line(_record(50)).replace(b'"label": "', b'"label": "\xff')),
    ("non-ascii label", _line(_record(50, label="Zufall \u00fc"))),
    ("not json", b'{"unit_id": "u9", "met}\n'),
    ("array", b"[1, 2]\n"),
    ("repeated unit", _line(GOOD[3])),
    ("other suite", _line(_record(50, suite="ablation"))),
    ("other version", _line(_record(50, suite_version=2))),
    ("no success", _line({k: v for k, v in _record(50).items() if k != "success"})),
    ("null success", _line(_record(50, success=None))),
    ("world-model null success", _line(_record(50, success=None, capability="world_model"))),
    ("float steps", _line(_record(50, steps=3.0))),
    ("bool seed", _line(_record(50, seed=True))),
    ("bool metric", _line(_record(50, metrics={"action_error": True}))),
    ("string metric", _line(_record(50, metrics={"action_error": "high"}))),
    ("nested metric", _line(_record(50, metrics={"action_error": {"x": 1}}))),
    ("metrics not a mapping", _line(_record(50, metrics=[1, 2]))),
    ("dotted metric key", _line(_record(50, **{"metrics.action_error": 1.0}))),
    ("run_id key", _line(_record(50, run_id="x"))),
    ("duplicate key", _line(_record(50)).replace(b'"label": ', b'"label": "dup", "label": ', 1)),
    ("deep nesting", _line(_record(50, policy_info={"x": json.loads("[" * 900 + "]" * 900)}))),
    ("long digits", _line(_record(50))[:-2] + b', "zz": ' + b"1" * 5000 + b"}\n"),
    ("date-like task", _line(_record(50, task="2026-12-24"))),
    ("int variant", _line(_record(50, variant=3))),
    ("list variant", _line(_record(50, variant=["a"]))),
    ("dict variant", _line(_record(50, variant={"a": 1}))),
    ("string suite_version", _line(_record(50, suite_version="1"))),
])
def test_odd_files_read_as_load_runs_reads_them(tmp_path, case, bad):
    at = len(GOOD) if case == "torn tail" else 5
    lines = [_line(r) for r in GOOD]
    lines.insert(at, bad)
    d = _folder(tmp_path, "r", lines)
    _same_outcome([d])
