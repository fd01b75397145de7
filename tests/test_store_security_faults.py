"""Issue 34: the store, the parts cache, checkpoints, suite paths, LeRobot path templates and the policy
server against faults and hostile input. Every test runs the real code (nothing under test is mocked);
a property that does not hold fails its test.

"A clear error" means a HarnessError (harness/core/errors.py: what the CLI reports as one message, no
traceback), naming what failed. Full-disk and read-only tests mount a small tmpfs (root only; skipped
with the reason where mounting is not allowed)."""

from __future__ import annotations

import ast
import dataclasses
import gc
import ipaddress
import json
import os
import pickle
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from harness.core.errors import ConfigError, HarnessError, StoreError
from harness.store import EPISODES, RunStore, load_runs, read_jsonl

ROOT = Path(__file__).resolve().parent.parent
SOURCE_DIRS = ("harness", "methods", "tasks", "benchmarks")
pytestmark = pytest.mark.timeout(120)

MANIFEST = {"suite": "s", "suite_version": 1, "suite_sha256": "abc", "profile": "ci"}


def rec(uid: str, **kw) -> dict:
    return {"unit_id": uid, "suite": "s", "suite_version": 1, "profile": "ci", "method": "m", "label": "M",
            "task": "t", "regime": "id", "seed": 1, "success": True, "steps": 3, **kw}


def line(obj) -> str:
    return json.dumps(obj, sort_keys=True) + "\n"


def source_files():
    for d in SOURCE_DIRS:
        yield from sorted((ROOT / d).rglob("*.py"))


# == 1. the store ===================================================================================

def test_a_second_writer_is_refused_with_the_owners_pid(tmp_path):
    """The owner is another process; the refusal must name its pid (not the refused process's own)."""
    root = tmp_path / "run"
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        from harness.store import RunStore
        store = RunStore.open({str(root)!r}, {MANIFEST!r}, {{}})
        print("ready", flush=True)
        sys.stdin.readline()
        store.close()
    """)
    owner = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert owner.stdout.readline().strip() == "ready"
        with pytest.raises(StoreError) as e:
            RunStore.open(root, MANIFEST, {})
        msg = str(e.value)
        assert "another harness process" in msg
        assert re.search(rf"(?<!\d){owner.pid}(?!\d)", msg.replace(str(root), "")), \
            f"the refusal does not name the owner's pid {owner.pid}: {msg!r}"
    finally:
        owner.stdin.close()
        owner.wait(timeout=30)


# (case id, lines of episodes.jsonl, the file line the error must name)
HAND_EDITED = [
    ("bad-json-middle", [line(rec("a")), '{"unit_id": "b", "method": \n', line(rec("c"))], 2),
    ("null-middle", [line(rec("a")), "null\n", line(rec("c"))], 2),
    ("duplicate-unit", [line(rec("a")), line(rec("b")), line(rec("a"))], 3),
    ("duplicate-after-blank-line", [line(rec("a")), "\n", line(rec("b")), line(rec("a"))], 4),
    ("record-of-another-suite", [line(rec("a")), line(rec("b", suite="other")), line(rec("c"))], 2),
]


@pytest.mark.parametrize("reader", ["resume", "load_runs"])
@pytest.mark.parametrize("lines,bad_line", [c[1:] for c in HAND_EDITED], ids=[c[0] for c in HAND_EDITED])
def test_a_hand_edited_results_file_is_reported_with_path_and_line_not_half_read(tmp_path, reader, lines, bad_line):
    root = tmp_path / "run"
    RunStore.open(root, MANIFEST, {}).close()
    path = root / EPISODES
    path.write_text("".join(lines))
    before = path.read_bytes()
    with pytest.raises(StoreError) as e:
        if reader == "resume":
            RunStore.open(root, MANIFEST, {}).close()
        else:
            load_runs([root])
    msg = str(e.value)
    assert str(path) in msg, msg
    assert re.search(rf"\b(line|record) {bad_line}\b", msg), f"expected line {bad_line} named: {msg!r}"
    assert path.read_bytes() == before  # refused, not repaired or rewritten


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 64 KiB tmpfs; yields (mount point, remount(options))."""
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("needs root and mount(8) to mount a small tmpfs")
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")

    def remount(opts: str) -> None:
        subprocess.run(["mount", "-o", f"remount,{opts}", str(mnt)], check=True, capture_output=True)

    try:
        yield mnt, remount
    finally:
        gc.collect()  # file objects a failed close left behind
        if subprocess.run(["umount", str(mnt)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _fill_disk(root: Path) -> dict:
    """A run (its own process, as `harness run` is) logging units until the disk is full, closing the store
    in a `finally` as the runner does; what it logged and the error it ended with."""
    code = textwrap.dedent(f"""
        import json, sys
        sys.path.insert(0, {str(ROOT)!r})
        from harness.store import RunStore
        logged, err = [], None
        try:
            with RunStore.open({str(root)!r}, {MANIFEST!r}, {{}}) as store:
                for i in range(100_000):
                    uid = f"u{{i:05d}}"
                    store.append({{**{rec("")!r}, "unit_id": uid, "pad": "x" * 200}})
                    logged.append(uid)
        except Exception as e:
            err = e
        print(json.dumps({{"logged": logged, "error": None if err is None else str(err),
                           "error_types": [] if err is None else [c.__name__ for c in type(err).__mro__]}}))
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _resumed_ids(root: Path) -> list[str]:
    """The units a fresh process resuming the folder finds (the process that failed has ended)."""
    code = (f"import sys, json; sys.path.insert(0, {str(ROOT)!r})\n"
            "from harness.store import RunStore\n"
            f"s = RunStore.open({str(root)!r}, {MANIFEST!r}, {{}})\n"
            "print(json.dumps([r['unit_id'] for r in s.records()])); s.close()\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_a_full_disk_loses_nothing_already_logged(small_tmpfs):
    mnt, remount = small_tmpfs
    root = mnt / "run"
    run = _fill_disk(root)
    logged = run["logged"]
    assert run["error"] is not None and len(logged) > 10
    remount("size=1m")
    ids = _resumed_ids(root)
    assert ids[:len(logged)] == logged and len(ids) <= len(logged) + 1  # at most the unit being written


def test_a_full_disk_ends_with_a_clear_error(small_tmpfs):
    mnt, _ = small_tmpfs
    root = mnt / "run"
    run = _fill_disk(root)
    err, types = run["error"], run["error_types"]
    assert err is not None
    assert "HarnessError" in types, f"the run ends with {types[0]}: {err} (a traceback in the CLI)"
    assert str(root) in err and "space" in err.lower(), err


def test_a_read_only_run_folder_ends_with_a_clear_error_and_keeps_its_log(small_tmpfs):
    mnt, remount = small_tmpfs
    root = mnt / "run"
    with RunStore.open(root, MANIFEST, {}) as store:
        store.append(rec("a"))
        store.append(rec("b"))
    before = (root / EPISODES).read_bytes()
    remount("ro")
    try:
        RunStore.open(root, MANIFEST, {}).close()
        err = None
    except Exception as e:  # noqa: BLE001
        err = e
    finally:
        gc.collect()
        remount("rw")
    assert (root / EPISODES).read_bytes() == before
    assert [r["unit_id"] for r in read_jsonl(root / EPISODES)] == ["a", "b"]
    assert err is not None, "a read-only folder was opened for writing"
    assert isinstance(err, HarnessError), f"ends with {type(err).__name__}: {err} (a traceback in the CLI)"
    assert str(root) in str(err) and "read-only" in str(err).lower(), str(err)


def test_a_run_folder_that_cannot_be_created_ends_with_a_clear_error(tmp_path):
    """No mount needed: a run folder whose parent is a file (root ignores chmod)."""
    parent = tmp_path / "results"
    parent.write_text("not a folder")
    with pytest.raises(Exception) as e:
        RunStore.open(parent / "run", MANIFEST, {})
    assert isinstance(e.value, HarnessError), f"ends with {type(e.value).__name__}: {e.value}"
    assert str(parent) in str(e.value)
    assert parent.read_text() == "not a folder"


# == 2. the parts cache =============================================================================

def test_a_cached_part_changed_on_disk_is_detected_and_not_loaded(tmp_path):
    from harness.parts import FolderPartsCache

    payload = bytes(range(256)) * 8
    builds = []

    def build(folder: Path) -> None:
        builds.append(folder)
        (folder / "decoder.safetensors").write_bytes(payload)
        (folder / "decoder_config.json").write_text('{"d": 4}')

    first = FolderPartsCache(tmp_path / "components").get_or_build("decoder", {"d": 4}, build)
    weights = first / "decoder.safetensors"
    assert weights.read_bytes() == payload and len(builds) == 1
    st = weights.stat()
    tampered = bytearray(payload)
    tampered[100] ^= 0xFF  # same size; the old times put back: only the content tells
    weights.write_bytes(bytes(tampered))
    os.utime(weights, ns=(st.st_atime_ns, st.st_mtime_ns))

    try:
        again = FolderPartsCache(tmp_path / "components").get_or_build("decoder", {"d": 4}, build)
    except HarnessError as e:  # refused, naming the part
        assert first.name in str(e), str(e)
        return
    assert len(builds) == 2 and (again / "decoder.safetensors").read_bytes() == payload, \
        f"{again}: a part whose weights changed on disk after it was built was handed out as it is"


# == 3. checkpoints ==================================================================================

PICKLING_MODULES = {"pickle", "cPickle", "_pickle", "dill", "cloudpickle", "joblib", "shelve"}


def _aliases(tree: ast.AST) -> dict[str, str]:
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                out[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.module:
            for a in node.names:
                out[a.asname or a.name] = f"{node.module}.{a.name}"
    return out


def _dotted(func: ast.AST, aliases: dict[str, str]) -> str | None:
    parts = []
    while isinstance(func, ast.Attribute):
        parts.append(func.attr)
        func = func.value
    if not isinstance(func, ast.Name):
        return None
    parts.append(aliases.get(func.id, func.id))
    return ".".join(reversed(parts))


def _kw(call: ast.Call, name: str):
    for k in call.keywords:
        if k.arg == name:
            return k.value
    return None


def _is_const(node, value) -> bool:
    return isinstance(node, ast.Constant) and node.value is value


def unsafe_deserialisation(text: str, label: str) -> list[str]:
    tree = ast.parse(text, label)
    aliases = _aliases(tree)
    where = lambda n: f"{label}:{n.lineno}"  # noqa: E731
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            for n in names:
                if n.split(".")[0] in PICKLING_MODULES:
                    found.append(f"{where(node)}: imports {n}")
        if not isinstance(node, ast.Call):
            continue
        name = _dotted(node.func, aliases) or ""
        attr = node.func.attr if isinstance(node.func, ast.Attribute) else name
        if name in ("torch.load", "torch.serialization.load") and not _is_const(_kw(node, "weights_only"), True):
            found.append(f"{where(node)}: {name} without weights_only=True")
        elif name in ("torch.save", "torch.serialization.save"):
            found.append(f"{where(node)}: {name} (checkpoints go through safetensors)")
        elif name in ("numpy.load", "numpy.lib.npyio.load") and _kw(node, "allow_pickle") is not None \
                and not _is_const(_kw(node, "allow_pickle"), False):
            found.append(f"{where(node)}: {name} with allow_pickle not False")
        elif attr == "read_pickle" or name.split(".")[0] in PICKLING_MODULES:
            found.append(f"{where(node)}: {name or attr}")
        elif name in ("yaml.unsafe_load", "yaml.full_load", "yaml.unsafe_load_all", "yaml.full_load_all"):
            found.append(f"{where(node)}: {name}")
        elif name in ("yaml.load", "yaml.load_all"):
            loader = _kw(node, "Loader") or (node.args[1] if len(node.args) > 1 else None)
            if not (loader is not None and (_dotted(loader, aliases) or "").endswith(("SafeLoader", "CSafeLoader"))):
                found.append(f"{where(node)}: {name} without a SafeLoader")
    return found


class _Unpickled(Exception):
    pass


def _boom():
    raise _Unpickled("a checkpoint was unpickled")


class _Bomb:
    def __reduce__(self):
        return (_boom, ())


def test_checkpoints_are_safetensors_and_nothing_read_is_unpickled(tmp_path):
    probe = ("import numpy as np, torch, yaml\nfrom pickle import loads\n"
             "torch.load(f)\ntorch.load(f, weights_only=False)\nloads(b)\nnp.load(f, allow_pickle=True)\n"
             "yaml.load(s)\ntorch.save(m, f)\n"
             "torch.load(f, weights_only=True)\nnp.load(f)\nyaml.load(s, Loader=yaml.SafeLoader)\n")
    assert len(unsafe_deserialisation(probe, "probe")) == 7  # the scan sees what it looks for
    found = [f for p in source_files() for f in unsafe_deserialisation(p.read_text(), str(p.relative_to(ROOT)))]
    assert not found, "unsafe deserialisation in the harness's sources:\n" + "\n".join(found)

    from safetensors import safe_open
    from torch import nn

    from methods.common.checkpoint import load_weights, save_checkpoint

    Cfg = dataclasses.make_dataclass("Cfg", [("d", int, 2)])
    module = nn.Linear(2, 2)
    save_checkpoint(module, Cfg(), tmp_path / "ck", "net")
    assert sorted(p.name for p in (tmp_path / "ck").iterdir()) == ["net.safetensors", "net_config.json"]
    with safe_open(str(tmp_path / "ck" / "net.safetensors"), "pt") as f:
        assert sorted(f.keys()) == ["bias", "weight"]
    # A pickle under a checkpoint's name is refused without being unpickled.
    (tmp_path / "ck" / "net.safetensors").write_bytes(pickle.dumps(_Bomb()))
    with pytest.raises(Exception) as e:
        load_weights(nn.Linear(2, 2), tmp_path / "ck", "net")
    assert not isinstance(e.value, _Unpickled)


# == 4. suite files ==================================================================================

SUITE = """\
name: paths
version: 1
tasks: [robosuite/Lift]
methods: [random]
"""


def _lerobot_stub(folder: Path) -> Path:
    (folder / "meta").mkdir(parents=True)
    (folder / "meta" / "info.json").write_text('{"codebase_version": "v3.0"}')
    return folder


def _suite_case(tmp_path: Path, monkeypatch, case: str):
    """(load, field): `load()` reads a suite (or the corpus file its `pretrain` names) with one hostile path."""
    from harness.corpus import load_corpus
    from harness.suite import load_suite

    lab = _lerobot_stub(tmp_path / "lab")
    (tmp_path / "suites").mkdir()
    suite = tmp_path / "suites" / "s.yaml"
    corpus = tmp_path / "suites" / "c.yaml"
    monkeypatch.chdir(lab)  # /proc/self/cwd: a system folder that leads to a real dataset
    task = "robosuite/Lift"
    if case.startswith("replay"):
        value = "../lab" if case.endswith("dotdot") else "/proc/self/cwd"
        suite.write_text(SUITE + f"replay_data:\n  {task}: {value}\n")
        return (lambda: load_suite(suite)), f"replay_data.{task}"
    if case.startswith("pretrain"):
        value = "../corpora/c.yaml" if case.endswith("dotdot") else "/etc/pointaction/c.yaml"
        suite.write_text(SUITE + f"pretrain: {value}\n")
        return (lambda: load_suite(suite)), "pretrain"
    value = "../lab" if case.endswith("dotdot") else "/proc/self/cwd"
    corpus.write_text(f"name: c\nversion: 1\nsources:\n  - lerobot: {value}\n")
    return (lambda: load_corpus(corpus)), "sources[0].lerobot"


@pytest.mark.parametrize("case", ["replay-dotdot", "replay-system", "pretrain-dotdot", "pretrain-system",
                                  "corpus-lerobot-dotdot", "corpus-lerobot-system"])
def test_a_suite_cannot_name_paths_outside_the_run_and_cache_folders(tmp_path, monkeypatch, case):
    load, field = _suite_case(tmp_path, monkeypatch, case)
    try:
        got = load()
    except ConfigError as e:
        assert f"'{field}'" in str(e), f"refused without naming field {field!r}: {e}"
        return
    pytest.fail(f"field {field!r}: a path with '..' or into a system folder was accepted: {got!r:.300}")


# == 5. the LeRobot dataset reader ===================================================================

KEY = "observation.images.cam"
N = 3


def _lerobot(root: Path, info_over: dict, video: bool = False) -> Path:
    import pandas as pd

    from tasks.demos import DATA_PATH, VIDEO_PATH

    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    pd.DataFrame({"episode_index": [0] * N, "frame_index": list(range(N)), "index": list(range(N)),
                  "timestamp": [i / 10 for i in range(N)], "action": [[0.0, 1.0]] * N}
                 ).to_parquet(root / "data" / "chunk-000" / "file-000.parquet")
    row = {"episode_index": [0], "data/chunk_index": [0], "data/file_index": [0], "length": [N],
           "dataset_from_index": [0], "dataset_to_index": [N], "tasks": [["push the cube"]]}
    info = {"codebase_version": "v3.0", "fps": 10, "total_episodes": 1, "data_path": DATA_PATH,
            "features": {"action": {"dtype": "float32", "shape": [2]}}}
    if video:
        row.update({f"videos/{KEY}/chunk_index": [0], f"videos/{KEY}/file_index": [0],
                    f"videos/{KEY}/from_timestamp": [0.0], f"videos/{KEY}/to_timestamp": [N / 10]})
        info["features"][KEY] = {"dtype": "video", "shape": [8, 8, 3], "names": ["height", "width", "channels"]}
        info["video_path"] = VIDEO_PATH
    pd.DataFrame(row).to_parquet(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    info.update(info_over)
    (root / "meta" / "info.json").write_text(json.dumps(info))
    return root


@pytest.mark.parametrize("case", ["data-dotdot", "data-abs", "video-dotdot", "video-abs", "geometry-dotdot",
                                  "geometry-abs"])
def test_lerobot_templates_that_leave_the_dataset_root_are_refused(tmp_path, case):
    from tasks.demos import read_episode
    from tasks.importers import LeRobotV3

    outside = tmp_path / "outside"
    outside.mkdir()
    kind, how = case.split("-")
    ds = _lerobot(tmp_path / "control", {})
    assert LeRobotV3(ds).episode(0, frames=None)["action"].shape == (N, 2)  # the fixture reads when in bounds

    def rel_or_abs(name: str) -> str:
        return f"../outside/{name}" if how == "dotdot" else str(outside / name)

    root = tmp_path / "ds"
    if kind == "data":
        shutil.copy(ds / "data" / "chunk-000" / "file-000.parquet", outside / "evil.parquet")
        _lerobot(root, {"data_path": rel_or_abs("evil.parquet")})
        read, field = (lambda: LeRobotV3(root).episode(0, frames=None)), "data_path"
    elif kind == "video":
        (outside / "clip.mp4").write_bytes(b"\0" * 64)
        _lerobot(root, {"video_path": rel_or_abs("clip.mp4")}, video=True)
        read, field = (lambda: LeRobotV3(root).episode(0, frames=None)), "video_path"
    else:
        np.savez(outside / "geo_0.npz", depth=np.ones((N, 2, 2), np.float32), robot_mask=np.zeros((N, 2, 2), bool),
                 intrinsics=np.repeat(np.eye(3)[None], N, 0), cam2world=np.repeat(np.eye(4)[None], N, 0))
        _lerobot(root, {"pointaction": {"geometry_path": rel_or_abs("geo_{episode_index}.npz")}})
        read, field = (lambda: read_episode(root, 0, indices=list(range(N)))), "geometry_path"
    try:
        got = read()
    except HarnessError as e:
        assert field in str(e), f"refused, but not for {field}: {e}"
        return
    pytest.fail(f"info.json's {field} led outside {root} and was read: {sorted(got)}")


# == 6. servers ======================================================================================

BIND_PATTERN = re.compile(r"websockets\.(sync\.)?server|asyncio\.start_server|socketserver|http\.server|"
                          r"\.bind\(|\.listen\(|create_server|serve_forever")


def _loopback(host: str) -> bool:
    return host == "localhost" or ipaddress.ip_address(host).is_loopback


def test_servers_bind_loopback_by_default_and_compare_tokens_in_constant_time():
    import inspect

    from harness import cli
    from harness.core.api import TaskSpec
    from harness.serve import PolicyServer, ServeOptions
    from methods.reference.random_policy import RandomMethod

    binders = sorted(str(p.relative_to(ROOT)) for p in source_files() if BIND_PATTERN.search(p.read_text()))
    assert binders == ["harness/serve.py"], f"modules that open a listening socket: {binders}"

    assert _loopback(ServeOptions(method="random").host)
    assert _loopback(inspect.signature(PolicyServer.__init__).parameters["host"].default)
    assert _loopback(cli.build_parser().parse_args(["serve", "random"]).host)
    spec = TaskSpec(name="fake/Task", simulator="fake", robot="panda", instruction="x", horizon=5,
                    control="pd_joint_delta", action_dim=2, action_low=-np.ones(2, np.float32),
                    action_high=np.ones(2, np.float32), control_dt=0.05, proprio_dim=2, image_size=(8, 8))
    server = PolicyServer(RandomMethod(), spec, port=0, log=lambda m: None)
    server.start()
    try:
        assert ipaddress.ip_address(server.server.socket.getsockname()[0]).is_loopback
    finally:
        server.close()

    tree = ast.parse((ROOT / "harness" / "serve.py").read_text())
    aliases = _aliases(tree)
    digests = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
               and _dotted(n.func, aliases) in ("hmac.compare_digest", "secrets.compare_digest")]
    assert digests, "the token is not compared with hmac.compare_digest / secrets.compare_digest"
    plain = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Compare)
             and any(isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)) for op in n.ops)
             and re.search(r"token|api.?key|authorization", ast.unparse(n), re.I)]
    assert not plain, f"harness/serve.py compares the token with ==/in at lines {plain}"
