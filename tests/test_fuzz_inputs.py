"""Issue 34, input hardening: the readers of untrusted input, fuzzed with hypothesis.

Each property: for any generated input the reader either succeeds or raises one of the error types it
documents (with a non-empty, bounded message), within HANG_S seconds. Anything else escaping (a KeyError,
TypeError, UnicodeDecodeError, RecursionError, OSError, a pandas or pyarrow error, ...) fails the test and
hypothesis prints the minimal input.

    1. suite YAML      harness.suite.load_suite                      -> ConfigError
    2. results files   harness.store.read_jsonl / load_runs / RunStore.open, harness.results.load_source
                                                                     -> StoreError (any HarnessError)
    3. LeRobot v3      tasks.importers.LeRobotV3 (+ .episode), tasks.demos.read_episode -> HarnessError
    4. served request  methods.remote.openpi_wire.unpack, groot_wire.unpack -> ValueError (their docstring);
                       harness.serve.PolicyServer.decode            -> BadRequest

The number of inputs each reader was tried on is printed at the end of the module (no -s needed).
Deterministic (derandomize=True) and no example database (nothing is written into the repository).
"""

from __future__ import annotations

import copy
import io
import json
import os
import shutil
import signal
import string
import time
from collections import Counter
from fractions import Fraction
from pathlib import Path

import msgpack
import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from harness.core.errors import HarnessError

ROOT = Path(__file__).resolve().parent.parent
HANG_S = 5.0  # per example: a reader that takes longer on a small input counts as hung
MAX_MESSAGE = 64 * 1024  # an error message longer than this (from an input of a few KB) is not "clear"
pytestmark = pytest.mark.timeout(180, method="thread")  # last-resort guard per test (SIGALRM is ours)

SHRINK_S = 2  # seconds hypothesis may spend shrinking each failure (its default, 300, would blow the budget)
TRIED: Counter = Counter()

try:  # hypothesis has no public setting for this: its engine reads the module constant at each shrink
    from hypothesis.internal.conjecture import engine as _engine

    _engine.MAX_SHRINKING_SECONDS = SHRINK_S
except (ImportError, AttributeError):  # pragma: no cover - another hypothesis layout: its default applies
    pass


def fuzz(n: int):
    return settings(max_examples=n, deadline=None, derandomize=True, database=None, print_blob=False,
                    suppress_health_check=list(HealthCheck))


@pytest.fixture(scope="module", autouse=True)
def report_counts(request):
    yield
    line = "fuzz inputs tried per reader: " + ", ".join(f"{k}={v}" for k, v in sorted(TRIED.items()))
    capman = request.config.pluginmanager.get_plugin("capturemanager")
    if capman is not None:
        with capman.global_and_fixture_disabled():
            print("\n" + line, flush=True)
    else:
        print(line)


class ReaderHang(Exception):
    """The reader ran past HANG_S on one input."""


def _alarm(signum, frame):
    raise ReaderHang(f"reader still running after {HANG_S} s")


def check(reader: str, allowed, fn, *args, input_size: int = 0, **kw):
    """fn(*args) succeeds or raises one of `allowed` with a clear message; any other exception escapes."""
    TRIED[reader] += 1
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, HANG_S)
    t0 = time.perf_counter()
    try:
        try:
            out = fn(*args, **kw)
        except allowed as e:
            out = e
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    elapsed = time.perf_counter() - t0
    # a C-level loop defers the alarm until it returns: check the clock too
    assert elapsed < HANG_S, f"{reader}: {elapsed:.1f} s on one input (a hang)"
    if isinstance(out, BaseException):
        msg = str(out)
        assert msg.strip(), f"{reader}: {type(out).__name__} with an empty message"
        assert len(msg) <= max(MAX_MESSAGE, 16 * input_size), (
            f"{reader}: a {len(msg)}-character {type(out).__name__} message from a {input_size}-byte input")
    return out


# -- shared strategies -----------------------------------------------------------------------------
ODD_STRINGS = ["", " ", "..", "../..", "/", "/etc/passwd", "\x00", "x" * 300, "ci", "small", "paper", "demo",
               "per-task", "sim15/seen", "random", "policy", "world_model", "id", "corpus/sim-pretrain",
               "{chunk_index}", "{", "}", "%s", "\u00e9\u4e2d\U0001f600"]
ODD_INTS = [0, -1, 1, 2, -(2 ** 63), 2 ** 63, 2 ** 64, 10 ** 30, -(10 ** 30)]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-1000, 1000), st.sampled_from(ODD_INTS),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
                    st.sampled_from(ODD_STRINGS))


def values(keys):
    return st.recursive(scalars, lambda ch: st.lists(ch, max_size=4) | st.dictionaries(keys, ch, max_size=4),
                        max_leaves=10)


def _slots(doc, path=()):
    """Every (path, container, key) in a nested dict/list document."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in list(items):
        out.append((path + (k,), doc, k))
        out += _slots(v, path + (k,))
    return out


def _containers(doc):
    return [doc] + [v for _, c, k in _slots(doc) for v in [c[k]] if isinstance(v, (dict, list))]


def mutate(data, doc, keys, vals, n_max=3):
    """1..n_max structural mutations of a copy of `doc`: delete, replace with a value of the wrong
    type/size, add a key (unknown, or a known one at the wrong level)."""
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(1, n_max), label="mutations")):
        op = data.draw(st.sampled_from(["delete", "replace", "replace", "add"]), label="op")
        slots = _slots(doc)
        if op in ("delete", "replace") and slots:
            _, c, k = data.draw(st.sampled_from(slots), label="where")
            if op == "delete":
                del c[k]
            else:
                c[k] = data.draw(vals, label="value")
        else:
            c = data.draw(st.sampled_from(_containers(doc)), label="into")
            v = data.draw(vals, label="value")
            if isinstance(c, dict):
                c[data.draw(keys, label="key")] = v
            else:
                c.append(v)
    return doc


def alias_chain(levels: int, leaf: str = "xxxxxxxx"):
    """Nested lists that share references: YAML writes them as anchors and aliases, so a file of
    ~45 bytes a level stands for 9**levels strings once expanded (a "billion laughs")."""
    node = [leaf] * 9
    chain = [node]
    for _ in range(levels - 1):
        node = [node] * 9
        chain.append(node)
    return chain


# == 1. suite YAML =================================================================================
from harness.suite import TOP_KEYS, PROFILE_KEYS, METHOD_KEYS, SEED_KEYS, load_suite  # noqa: E402

from harness.core.errors import ConfigError  # noqa: E402

SUITE_BASES = {name: yaml.safe_load((ROOT / "harness" / "suites" / f"{name}.yaml").read_text())
               for name in ("simulation", "gen4d")}
KNOWN_KEYS = sorted(TOP_KEYS | PROFILE_KEYS | METHOD_KEYS | SEED_KEYS)
yaml_keys = st.one_of(st.sampled_from(KNOWN_KEYS), st.sampled_from(KNOWN_KEYS), st.sampled_from(KNOWN_KEYS),
                      st.text(max_size=8), st.integers(-5, 5), st.none(), st.booleans(), st.floats(allow_nan=False))
yaml_values = values(yaml_keys)
YAML_TOKENS = ["name", "version", "tasks", "methods", "profiles", "seeds", "episodes", "ci", "small", ":", ": ",
               "-", "- ", "[", "]", "{", "}", ",", "\n", "\n  ", "  ", "'", '"', "&a ", "*a", "!!python/object:os.system",
               "!!python/object/apply:os.system [echo]", "!!binary", "!!set", "!!omap", "!foo", "? ", "---", "...",
               "%YAML 1.1\n", "#", "|", ">", "~", "null", "1", "-1", "1e999", ".nan", "0x1F", "2020-01-01", "x",
               "\t", "\x00", "\ufeff", "<<: ", "*b"]


@pytest.fixture(scope="module")
def suite_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_suite")


def _load_suite_text(suite_dir: Path, raw: bytes):
    p = suite_dir / "suite.yaml"
    p.write_bytes(raw)
    return check("suite", ConfigError, load_suite, p, input_size=len(raw))


def test_suite_bases_load(suite_dir):
    for name, doc in SUITE_BASES.items():
        out = _load_suite_text(suite_dir, yaml.safe_dump(doc, sort_keys=False).encode())
        assert not isinstance(out, Exception), out


@fuzz(400)
@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(str.encode),
                     st.lists(st.sampled_from(YAML_TOKENS), max_size=60).map(lambda t: "".join(t).encode())))
def test_suite_reader_random_bytes(suite_dir, raw):
    _load_suite_text(suite_dir, raw)


@fuzz(500)
@given(data=st.data(), base=st.sampled_from(sorted(SUITE_BASES)))
def test_suite_reader_structured_mutations(suite_dir, data, base):
    doc = mutate(data, SUITE_BASES[base], yaml_keys, yaml_values)
    try:
        text = yaml.safe_dump(doc, sort_keys=False)
    except yaml.YAMLError:
        assume(False)
    _load_suite_text(suite_dir, text.encode())


@fuzz(60)
@given(base=st.sampled_from(sorted(SUITE_BASES)), levels=st.integers(0, 5), depth=st.integers(0, 1000),
       field=st.sampled_from(["description", "tasks", "regimes", "metrics", "name", "default_profile", "capability"]))
def test_suite_reader_nesting_and_aliases(suite_dir, base, levels, depth, field):
    """Shared (aliased) values and deep flow nesting in an otherwise valid suite."""
    doc = copy.deepcopy(SUITE_BASES[base])
    if levels:
        doc[field] = alias_chain(levels)
    if depth:
        doc.pop("image_size", None)
    text = yaml.safe_dump(doc, sort_keys=False)
    if depth:
        text += "image_size: " + "[" * depth + "]" * depth + "\n"
    _load_suite_text(suite_dir, text.encode())


# == 2. results files ==============================================================================
from harness.results import load_source, latest_runs  # noqa: E402
from harness.store import RunStore, load_runs, read_jsonl  # noqa: E402

GOOD_RECORDS = [{"unit_id": f"u{i}", "method": "random", "label": "Random", "task": "maniskill/PushCube",
                 "regime": "id", "seed": 100000 + i, "success": bool(i % 2), "steps": 10 + i, "suite": "simulation",
                 "suite_version": 1, "profile": "ci", "variant": None, "metrics": {"action_error": 0.5 + i}}
                for i in range(3)]
MANIFEST = {"suite": "simulation", "suite_version": 1, "suite_sha256": "0" * 64, "profile": "ci",
            "unit_ids_hash": "abc", "created": 1.0}
json_keys = st.one_of(st.sampled_from(sorted(GOOD_RECORDS[0]) + ["run_id", "i3d", "capability", "metrics.x"]),
                      st.text(max_size=8))
json_values = values(json_keys)


def _line_variants(data) -> bytes:
    kind = data.draw(st.sampled_from(["json", "record", "truncated", "bytes", "deep", "digits", "blank"]), label="line")
    if kind == "json":
        v = data.draw(json_values, label="json")
        return (json.dumps(v) + "\n").encode()
    if kind == "record":
        fresh = {**GOOD_RECORDS[0], "unit_id": "u-new"}  # not a repeat of a good line's unit: that check comes first
        rec = mutate(data, {"r": fresh}, json_keys, json_values, n_max=2).get("r", {})
        return (json.dumps(rec) + "\n").encode()
    if kind == "truncated":
        line = json.dumps(GOOD_RECORDS[1])
        return (line[:data.draw(st.integers(0, len(line)), label="cut")] + "\n").encode()
    if kind == "bytes":
        return data.draw(st.binary(max_size=40), label="bytes").replace(b"\n", b"") + b"\n"
    if kind == "deep":
        d = data.draw(st.integers(1, 100_000), label="depth")
        return b"[" * d + b"]" * d + b"\n"
    if kind == "digits":
        return b'{"x": ' + b"1" * data.draw(st.integers(1, 6000), label="digits") + b"}\n"
    return b"\n"


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_runs")


_n = Counter()


def _run_folder(runs_dir: Path, episodes: bytes, manifest: bytes | None = None) -> Path:
    _n["run"] += 1  # a fresh folder each time: a store left locked by an earlier input must not mask this one
    d = runs_dir / "runs" / f"r{_n['run']}"
    (d / "artifacts" / "i3d").mkdir(parents=True)  # what a gen4d run folder holds
    (d / "episodes.jsonl").write_bytes(episodes)
    (d / "manifest.json").write_bytes(manifest if manifest is not None else json.dumps(MANIFEST).encode())
    return d


def _read_run(d: Path, size: int, manifest: dict | None = None):
    check("results", HarnessError, read_jsonl, d / "episodes.jsonl", input_size=size)
    check("results", HarnessError, load_runs, [d], input_size=size)
    check("results", HarnessError, load_source, str(d), d.parent, input_size=size)

    def open_and_close():
        with RunStore.open(d, manifest or MANIFEST, {"command": "fuzz"}) as store:
            return store.done_ids()

    check("results", HarnessError, open_and_close, input_size=size)


def _good_lines() -> list[bytes]:
    return [(json.dumps(r) + "\n").encode() for r in GOOD_RECORDS]


def test_results_base_reads(runs_dir):
    d = _run_folder(runs_dir, b"".join(_good_lines()))
    assert len(load_runs([d])) == 3
    _read_run(d, 0)


@fuzz(150)
@given(raw=st.binary(max_size=400))
def test_results_reader_random_bytes(runs_dir, raw):
    _read_run(_run_folder(runs_dir, raw), len(raw))


@fuzz(300)
@given(data=st.data())
def test_results_reader_bad_lines_in_a_valid_file(runs_dir, data):
    lines = _good_lines()
    for _ in range(data.draw(st.integers(1, 2), label="bad lines")):
        lines.insert(data.draw(st.integers(0, len(lines)), label="at"), _line_variants(data))
    raw = b"".join(lines)
    if data.draw(st.booleans(), label="torn tail"):
        raw += b'{"unit_id": "u9", "met'
    _read_run(_run_folder(runs_dir, raw), len(raw))


@fuzz(80)
@given(data=st.data())
def test_results_reader_bad_manifest(runs_dir, data):
    kind = data.draw(st.sampled_from(["bytes", "json", "mutated"]), label="manifest")
    if kind == "bytes":
        raw = data.draw(st.binary(max_size=200), label="bytes")
    elif kind == "json":
        raw = json.dumps(data.draw(json_values, label="json")).encode()
    else:
        raw = json.dumps(mutate(data, MANIFEST, st.sampled_from(sorted(MANIFEST)) | st.text(max_size=6),
                                json_values, n_max=2)).encode()
    d = _run_folder(runs_dir, b"".join(_good_lines()), raw)
    _read_run(d, len(raw))
    check("results", HarnessError, latest_runs, d.parent, input_size=len(raw))
    check("results", HarnessError, load_source, "latest", d.parent, input_size=len(raw))
    shutil.rmtree(d)  # latest_runs reads every folder: keep only this one


# == 3. LeRobot v3 datasets ========================================================================
from tasks.demos import read_episode  # noqa: E402
from tasks.importers import LeRobotV3  # noqa: E402

LR_FPS, LR_HW, LR_KEY, LR_LENGTHS = 10, 16, "observation.images.front", [6, 5]
DATA_TEMPLATE = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_TEMPLATE = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
GEOMETRY_TEMPLATE = "geometry/episode_{episode_index:06d}.npz"


def make_lerobot(root: Path) -> Path:
    """A tiny valid LeRobot v3 folder in `harness demos`' layout: 2 episodes in one mpeg4 video file, one
    data file, one episodes file, tasks.parquet and the geometry extras read_episode reads."""
    import av

    starts = np.concatenate([[0], np.cumsum(LR_LENGTHS)])
    path = root / VIDEO_TEMPLATE.format(video_key=LR_KEY, chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True)
    with av.open(str(path), "w") as c:
        s = c.add_stream("mpeg4", rate=LR_FPS)
        s.width = s.height = LR_HW
        s.pix_fmt, s.time_base = "yuv420p", Fraction(1, LR_FPS)
        for i in range(starts[-1]):
            vf = av.VideoFrame.from_ndarray(np.full((LR_HW, LR_HW, 3), 10 * i, np.uint8), format="rgb24")
            vf.pts = i
            for p in s.encode(vf):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    rows, frames = [], []
    for e, n in enumerate(LR_LENGTHS):
        rows.append({"episode_index": e, "tasks": ["push the cube"], "length": n,
                     "dataset_from_index": int(starts[e]), "dataset_to_index": int(starts[e + 1]),
                     "data/chunk_index": 0, "data/file_index": 0, f"videos/{LR_KEY}/chunk_index": 0,
                     f"videos/{LR_KEY}/file_index": 0, f"videos/{LR_KEY}/from_timestamp": starts[e] / LR_FPS,
                     f"videos/{LR_KEY}/to_timestamp": starts[e + 1] / LR_FPS,
                     "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        for i in range(n):
            frames.append({"observation.state": np.full(3, i, np.float32), "action": np.full(4, i, np.float32),
                           "timestamp": np.float32(i / LR_FPS), "frame_index": i, "episode_index": e,
                           "index": int(starts[e] + i), "task_index": 0})
        geo = root / GEOMETRY_TEMPLATE.format(episode_index=e)
        geo.parent.mkdir(exist_ok=True)
        np.savez(geo, depth=np.ones((n, LR_HW, LR_HW), np.float32), robot_mask=np.zeros((n, LR_HW, LR_HW), bool),
                 intrinsics=np.tile(np.array([[8.0, 0, 8], [0, 8, 8], [0, 0, 1]]), (n, 1, 1)),
                 cam2world=np.tile(np.eye(4), (n, 1, 1)))
    (root / "data/chunk-000").mkdir(parents=True)
    pd.DataFrame(frames).to_parquet(root / DATA_TEMPLATE.format(chunk_index=0, file_index=0))
    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    pd.DataFrame(rows).to_parquet(root / "meta/episodes/chunk-000/file-000.parquet")
    pd.DataFrame({"task_index": [0]}, index=["push the cube"]).to_parquet(root / "meta/tasks.parquet")
    info = {"codebase_version": "v3.0", "robot_type": "panda", "total_episodes": 2, "total_frames": int(starts[-1]),
            "total_tasks": 1, "chunks_size": 1000, "fps": LR_FPS, "splits": {"train": "0:2"},
            "data_path": DATA_TEMPLATE, "video_path": VIDEO_TEMPLATE,
            "features": {LR_KEY: {"dtype": "video", "shape": [LR_HW, LR_HW, 3], "names": ["height", "width", "channels"],
                                  "info": {"video.height": LR_HW, "video.width": LR_HW, "video.codec": "mpeg4",
                                           "video.pix_fmt": "yuv420p", "video.fps": LR_FPS}},
                         "observation.state": {"dtype": "float32", "shape": [3], "names": None},
                         "action": {"dtype": "float32", "shape": [4], "names": None}},
            "pointaction": {"task": "maniskill/PushCube", "geometry_path": GEOMETRY_TEMPLATE}}
    (root / "meta/info.json").write_text(json.dumps(info, indent=2))
    return root


@pytest.fixture(scope="module")
def lerobot_base(tmp_path_factory):
    return make_lerobot(tmp_path_factory.mktemp("fuzz_lerobot_base") / "ds")


@pytest.fixture(scope="module")
def lerobot_work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_lerobot")


def _read_lerobot(root: Path, size: int):
    def read_all():
        ds = LeRobotV3(root)
        out = [len(ds), ds.episode(0, frames=None), ds.episode(1, frames=3)]
        return out

    check("lerobot", HarnessError, read_all, input_size=size)
    check("lerobot", HarnessError, read_episode, root, 0, None, input_size=size)


def _copy(base: Path, work: Path) -> Path:
    _n["lerobot"] += 1
    dst = work / f"ds{_n['lerobot']}"
    shutil.copytree(base, dst)
    return dst


TEMPLATES = [DATA_TEMPLATE, VIDEO_TEMPLATE, GEOMETRY_TEMPLATE, "../outside/{chunk_index}.parquet", "/etc/passwd",
             "/dev/zero", ".", "", "data", "{chunk_index.real}", "{chunk_index[0]}", "{0}", "{}", "{video_key}",
             "{episode_index}", "{chunk_index:03d", "{chunk_index!z}", "{chunk_index:s}", "{chunk_index:0300d}",
             "data/{chunk_index:>300}/x.parquet", "data/\x00.parquet", "{file_index.__class__}"]
info_keys = st.one_of(st.sampled_from(["codebase_version", "fps", "features", "data_path", "video_path",
                                       "total_episodes", "pointaction", "geometry_path", "info", "dtype", "shape",
                                       "names", "video.codec", "video.height", "video.fps", LR_KEY]),
                      st.text(max_size=6))
info_values = st.one_of(values(info_keys), st.sampled_from(TEMPLATES))


@pytest.fixture(scope="module")
def lerobot_info(lerobot_base):
    return json.loads((lerobot_base / "meta/info.json").read_text())


def test_lerobot_base_reads(lerobot_base):
    ds = LeRobotV3(lerobot_base)
    assert ds.episode(0, frames=None)["rgb"].shape == (LR_LENGTHS[0], LR_HW, LR_HW, 3)
    assert read_episode(lerobot_base, 1, None)["xyz"].shape == (LR_LENGTHS[1], LR_HW, LR_HW, 3)


@fuzz(200)
@given(data=st.data())
def test_lerobot_reader_malformed_info(lerobot_base, lerobot_work, lerobot_info, data):
    root = _copy(lerobot_base, lerobot_work)
    kind = data.draw(st.sampled_from(["bytes", "json", "mutated", "mutated", "template"]), label="info")
    if kind == "bytes":
        raw = data.draw(st.binary(max_size=200), label="bytes")
    elif kind == "json":
        raw = json.dumps(data.draw(values(info_keys), label="json")).encode()
    elif kind == "mutated":
        raw = json.dumps(mutate(data, lerobot_info, info_keys, info_values)).encode()
    else:
        info = copy.deepcopy(lerobot_info)
        field = data.draw(st.sampled_from(["data_path", "video_path", "geometry_path"]), label="field")
        (info["pointaction"] if field == "geometry_path" else info)[field] = data.draw(st.sampled_from(TEMPLATES))
        raw = json.dumps(info).encode()
    (root / "meta/info.json").write_bytes(raw)
    _read_lerobot(root, len(raw))
    shutil.rmtree(root)


LR_FILES = ["meta/info.json", "meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet",
            DATA_TEMPLATE.format(chunk_index=0, file_index=0),
            VIDEO_TEMPLATE.format(video_key=LR_KEY, chunk_index=0, file_index=0),
            GEOMETRY_TEMPLATE.format(episode_index=0)]


@fuzz(60)
@given(data=st.data())
def test_lerobot_reader_missing_or_corrupt_files(lerobot_base, lerobot_work, data):
    root = _copy(lerobot_base, lerobot_work)
    rel = data.draw(st.sampled_from(LR_FILES), label="file")
    f = root / rel
    how = data.draw(st.sampled_from(["delete", "bytes", "truncate", "directory"]), label="how")
    if how == "delete":
        f.unlink()
    elif how == "bytes":
        f.write_bytes(data.draw(st.binary(max_size=100), label="bytes"))
    elif how == "truncate":
        raw = f.read_bytes()
        f.write_bytes(raw[:data.draw(st.integers(0, len(raw) - 1), label="cut")])
    else:
        f.unlink()
        f.mkdir()
    _read_lerobot(root, 100)
    shutil.rmtree(root)


ROW_COLUMNS = ["episode_index", "length", "dataset_from_index", "dataset_to_index", "data/chunk_index",
               "data/file_index", f"videos/{LR_KEY}/chunk_index", f"videos/{LR_KEY}/file_index",
               f"videos/{LR_KEY}/from_timestamp", f"videos/{LR_KEY}/to_timestamp", "tasks"]
FRAME_COLUMNS = ["episode_index", "index", "frame_index", "timestamp", "action", "observation.state", "task_index"]
cell_values = st.one_of(st.none(), st.integers(-3, 3), st.sampled_from([10 ** 12, -(2 ** 62)]),
                        st.floats(allow_nan=True), st.sampled_from(["x", "", "0", "../../x"]))


@fuzz(60)
@given(data=st.data())
def test_lerobot_reader_bad_parquet_columns(lerobot_base, lerobot_work, data):
    """Valid parquet files whose columns are missing or of the wrong type."""
    root = _copy(lerobot_base, lerobot_work)
    which = data.draw(st.sampled_from(["meta/episodes/chunk-000/file-000.parquet",
                                       DATA_TEMPLATE.format(chunk_index=0, file_index=0)]), label="file")
    f = root / which
    df = pd.read_parquet(f)
    col = data.draw(st.sampled_from(ROW_COLUMNS if "meta" in which else FRAME_COLUMNS), label="column")
    if data.draw(st.booleans(), label="drop"):
        df = df.drop(columns=[col])
    else:
        v = data.draw(cell_values, label="value")
        df[col] = pd.Series([v] * len(df), dtype=object)
    try:
        df.to_parquet(f)
    except Exception:  # noqa: BLE001 - a column pyarrow cannot write: not an input a dataset can hold
        assume(False)
    _read_lerobot(root, 100)
    shutil.rmtree(root)


@fuzz(12)
@given(field=st.sampled_from(["data_path", "video_path", "geometry_path"]), absolute=st.booleans())
def test_lerobot_paths_stay_inside_the_dataset(lerobot_base, lerobot_work, lerobot_info, field, absolute):
    """A path template that leaves the dataset folder ('..' or absolute) is refused, not followed: here it
    names a real, valid file outside the folder, so following it would read something the dataset is not."""
    root = _copy(lerobot_base, lerobot_work)
    outside = lerobot_work / f"outside{_n['lerobot']}"
    template = {"data_path": DATA_TEMPLATE, "video_path": VIDEO_TEMPLATE, "geometry_path": GEOMETRY_TEMPLATE}[field]
    shutil.copytree(root / template.split("/")[0], outside / template.split("/")[0])
    target = str(outside / template) if absolute else os.path.relpath(outside, root) + "/" + template
    assert ".." in target or absolute
    info = copy.deepcopy(lerobot_info)
    (info["pointaction"] if field == "geometry_path" else info)[field] = target
    (root / "meta/info.json").write_text(json.dumps(info))
    shutil.rmtree(root / template.split("/")[0])  # only the outside copy is there to be read

    def read():
        LeRobotV3(root).episode(0, frames=None)
        read_episode(root, 0, None)

    out = check("lerobot", HarnessError, read, input_size=0)
    assert isinstance(out, HarnessError), f"{field} {target!r} was followed outside {root}"
    shutil.rmtree(root)


# == 4. served requests and the wire formats =======================================================
from harness.core.api import TaskSpec  # noqa: E402
from harness.serve import SERVE_OBS_KEYS, RESET_KEY, BadRequest, PolicyServer  # noqa: E402
from methods.reference.random_policy import RandomConfig, RandomMethod  # noqa: E402
from methods.remote import groot_wire, openpi_wire  # noqa: E402

PROPRIO = 3
DTYPES = ["<f4", "<f8", "|u1", "<i8", "|b1", "<f2", "|O", "|V4", "<c8", "<U3", "|S2", ">i4", "f", "int", "", "xx",
          "<M8[s]", "(2,)f4", "[('a', '<f4')]", "O", 0, None, 3.5]
msgpack_keys = st.one_of(st.text(max_size=8), st.binary(max_size=4),
                         st.sampled_from(list(SERVE_OBS_KEYS.values()) + [RESET_KEY]))
shape_values = st.one_of(st.lists(st.integers(-2, 5), max_size=4), st.lists(st.sampled_from(ODD_INTS + [2 ** 32]),
                                                                             max_size=3), scalars)
openpi_array = st.fixed_dictionaries({b"__ndarray__": st.sampled_from([True, 1, None])},
                                     optional={b"data": st.binary(max_size=64) | scalars,
                                               b"dtype": st.sampled_from(DTYPES) | st.text(max_size=4),
                                               b"shape": shape_values})
openpi_scalar = st.fixed_dictionaries({b"__npgeneric__": st.just(True)},
                                      optional={b"data": scalars | st.binary(max_size=9),
                                                b"dtype": st.sampled_from(DTYPES)})


def _packb(v):
    try:
        return msgpack.packb(v)
    except (OverflowError, TypeError, ValueError):  # an int past 64 bits: not a msgpack value
        return None


def _npy(arr_or_bytes):
    if isinstance(arr_or_bytes, bytes):
        return arr_or_bytes
    buf = io.BytesIO()
    np.save(buf, arr_or_bytes)
    return buf.getvalue()


groot_array = st.one_of(
    st.fixed_dictionaries({b"nd": st.sampled_from([True, False, 1, None])},
                          optional={b"type": st.sampled_from(DTYPES) | st.text(max_size=4),
                                    b"kind": st.sampled_from([b"", "", b"O", "x", None]),
                                    b"shape": shape_values, b"data": st.binary(max_size=64) | scalars}),
    st.fixed_dictionaries({"__ndarray_class__": st.just(True),
                           "as_npy": st.one_of(st.binary(max_size=80),
                                               st.sampled_from([np.zeros(3, np.float32), np.zeros((2, 2), "<U2"),
                                                                np.zeros(0, "|S0")]).map(_npy),
                                               st.binary(max_size=80).map(lambda b: _npy(np.zeros(2))[:60] + b))}))
msgpack_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(2 ** 63), 2 ** 64 - 1), st.floats(), st.text(max_size=8),
              st.binary(max_size=16), openpi_array, openpi_scalar, groot_array),
    lambda ch: st.lists(ch, max_size=4) | st.dictionaries(msgpack_keys, ch, max_size=4), max_leaves=10)
packed = msgpack_values.map(_packb).filter(lambda b: b is not None)


@fuzz(300)
@given(raw=st.one_of(st.binary(max_size=200), packed))
def test_wire_unpack(raw):
    check("wire", ValueError, openpi_wire.unpack, raw, input_size=len(raw))
    check("wire", ValueError, groot_wire.unpack, raw, input_size=len(raw))


def _spec() -> TaskSpec:
    return TaskSpec(name="fake/Task", simulator="fake", robot="panda", instruction="pick the cube", horizon=20,
                    control="pd_joint_delta", action_dim=4, action_low=-np.ones(4, np.float32),
                    action_high=np.ones(4, np.float32), control_dt=0.05, proprio_dim=PROPRIO, image_size=(8, 8))


class _NeedsImages(RandomMethod):
    needs_images = True


SERVERS = {"random": PolicyServer(RandomMethod(RandomConfig()), _spec(), port=0, log=lambda m: None),
           "needs-images": PolicyServer(_NeedsImages(RandomConfig()), _spec(), port=0, log=lambda m: None)}
GOOD_REQUEST = {"observation/image": np.zeros((8, 8, 3), np.uint8), "observation/state": np.zeros(PROPRIO, np.float32),
                "prompt": "pick the cube", "observation/depth": np.ones((8, 8), np.float32),
                "observation/camera/intrinsics": np.array([[4.0, 0, 4], [0, 4.0, 4], [0, 0, 1]]),
                "observation/camera/cam2world": np.eye(4), RESET_KEY: False}
array_values = st.one_of(
    st.sampled_from([np.zeros(3, np.float32), np.zeros((8, 8, 3), np.float32), np.zeros((8, 8), np.uint8),
                     np.zeros((2, 8, 8, 3), np.uint8), np.zeros((0, 0)), np.zeros((0, 0, 3), np.uint8), np.zeros(0),
                     np.array(3.0), np.full(PROPRIO, np.nan, np.float32), np.zeros(2, "<U2"), np.zeros(PROPRIO, bool),
                     np.zeros((3, 3)), np.zeros((4, 4)), np.zeros((3, 3), np.int8), np.zeros((8, 8), bool),
                     np.float32(1.0), np.array([1.0, 2.0]), np.zeros((8, 8), np.float16)]),
    st.lists(st.one_of(st.floats(), st.integers(-5, 5), st.lists(st.integers(0, 3), max_size=3)), max_size=4))
request_values = st.one_of(array_values, msgpack_values)


@fuzz(300)
@given(data=st.data(), server=st.sampled_from(sorted(SERVERS)))
def test_served_request_decode(data, server):
    req = dict(GOOD_REQUEST)
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        key = data.draw(st.sampled_from(sorted(req, key=repr)) | msgpack_keys, label="key")
        if data.draw(st.booleans(), label="delete") and key in req:
            del req[key]
        else:
            req[key] = data.draw(request_values, label="value")
    try:
        frame = openpi_wire.pack(req)
    except (TypeError, ValueError, OverflowError):  # not packable: no such frame can arrive
        assume(False)
    check("serve", BadRequest, SERVERS[server].decode, frame, input_size=len(frame))


@fuzz(150)
@given(frame=st.one_of(st.binary(max_size=200), st.text(max_size=20),
                       packed))
def test_served_request_decode_random(frame):
    check("serve", BadRequest, SERVERS["random"].decode, frame, input_size=len(frame))
