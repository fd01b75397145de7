"""`harness tables` over a run folder of one million episode rows: goal under 5 s.

The folder is synthesised (not timed) in a temporary directory from a committed run
(results/simulation-small: its manifest, and its 800 episode records cycled, each copy with its own seed
and unit_id), in the store's own line format (json.dumps(sort_keys=True), one record a line: about 700 MB
for a million). What is timed is `write_tables([run_dir], out)` (harness/tables/generate.py, what
`harness tables --source RUN --out DIR` runs): the episodes read, cells made, every table rendered and
written, into a fresh folder, after one call on the committed run (imports and registries warm).

Before / after: the same call on the first `compare_rows` rows, with the results reader's fast path
(harness.results._fast_episodes) switched off -- load_runs, json.loads per line, json_normalize and a pandas
groupby, what `harness tables` ran before -- and on; the tables the two write are compared byte for byte.

    .venv/bin/python benchmarks/bench_tables.py [--quick]     # --quick: 100,000 rows, compared on 10,000
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import main, result  # noqa: E402

SOURCE_RUN = ROOT / "results" / "simulation-small"
GOAL_S = 5.0


def synth_run(folder: Path, rows: int, source: Path = SOURCE_RUN) -> Path:
    """A run folder of `rows` episode records: the source run's manifest, its records cycled, each copy
    with its own seed and episode (+ 1000 a cycle, so seeds stay distinct) and unit_id."""
    from harness.store import EPISODES, MANIFEST, read_jsonl

    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source / MANIFEST, folder / MANIFEST)
    base = read_jsonl(source / EPISODES)
    with open(folder / EPISODES, "w") as fh:
        buf = []
        for i in range(rows):
            rec = dict(base[i % len(base)])
            cycle = i // len(base)
            rec["seed"] = rec["seed"] + 1000 * cycle
            rec["episode"] = rec["episode"] + 1000 * cycle
            rec["unit_id"] = hashlib.sha256(f"{rec['unit_id']}|{cycle}".encode()).hexdigest()[:24]
            buf.append(json.dumps(rec, sort_keys=True))
            if len(buf) == 10_000:
                fh.write("\n".join(buf) + "\n")
                buf = []
        if buf:
            fh.write("\n".join(buf) + "\n")
    return folder


def head_run(src: Path, folder: Path, rows: int) -> Path:
    """The first `rows` records of run folder `src` as a run folder of its own."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src / "manifest.json", folder / "manifest.json")
    with open(src / "episodes.jsonl", "rb") as fi, open(folder / "episodes.jsonl", "wb") as fo:
        for _, line in zip(range(rows), fi):
            fo.write(line)
    return folder


def timed_tables(run_dir: Path, out: Path, fast: bool = True) -> tuple[float, float, dict[str, bytes]]:
    """(wall s, CPU s of this process, {file: bytes}) of write_tables([run_dir], out); `fast=False` with the
    results reader's fast path off (what ran before it)."""
    import harness.results as results
    from harness.tables.generate import write_tables

    saved = results._fast_episodes
    if not fast:
        results._fast_episodes = lambda run_dir: None
    try:
        wall, cpu = time.perf_counter(), time.process_time()
        report = write_tables([str(run_dir)], out)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    finally:
        results._fast_episodes = saved
    assert any(type(item).__name__ == "Rendered" for _, item in report), "no table rendered"
    return wall, cpu, {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def run(quick: bool = False) -> list[dict]:
    rows, compare_rows = (100_000, 10_000) if quick else (1_000_000, 100_000)
    with tempfile.TemporaryDirectory(prefix="bench-tables-") as tmp:
        tmp = Path(tmp)
        timed_tables(SOURCE_RUN, tmp / "warm")  # imports, registries, oneDNN-free warm-up: not the store's cost
        t0 = time.perf_counter()
        big = synth_run(tmp / "simulation-small-bench", rows)
        synth_s = time.perf_counter() - t0
        small = head_run(big, tmp / "simulation-small-head", compare_rows)
        size_mb = (big / "episodes.jsonl").stat().st_size / 1e6
        load = os.getloadavg()[0]
        wall, cpu, _ = timed_tables(big, tmp / "out-big")
        old_wall, old_cpu, old_files = timed_tables(small, tmp / "out-old", fast=False)
        new_wall, new_cpu, new_files = timed_tables(small, tmp / "out-new", fast=True)
    same = old_files == new_files
    return [result(f"tables_{rows // 1000}k_rows", wall, "s", f"< {GOAL_S:g} s", wall < GOAL_S and same,
                   rows=rows, episodes_mb=round(size_mb, 1), synth_s=round(synth_s, 1), wall_s=round(wall, 3),
                   cpu_s=round(cpu, 3), load_average_1min=round(load, 2), cores=os.cpu_count(),
                   compare_rows=compare_rows, before_s=round(old_wall, 3), before_cpu_s=round(old_cpu, 3),
                   after_s=round(new_wall, 3), after_cpu_s=round(new_cpu, 3),
                   speedup=round(old_wall / new_wall, 1), tables_identical=same, files=sorted(new_files))]


if __name__ == "__main__":
    main(run, __doc__)
