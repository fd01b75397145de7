"""Every speed and memory benchmark of issue 35, one after another in this process's children, each printing
a figure measured as a ratio within its own run (never against an earlier run's seconds):

    .venv/bin/python benchmarks/run_all.py [--quick] [--only NAME ...] [--out results/benchmarks/latest.json]
                                           [--readme README.md]

`make bench` runs it. Each benchmark runs in a fresh interpreter (its imports, caches and peak memory are
its own). The figures go to --out as JSON, with the machine's provenance; --readme rewrites the table
between the README's `<!-- benchmarks -->` markers from them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# In the order of the list.
BENCHMARKS = ("bench_overhead", "bench_scaling", "bench_decoder", "bench_fps", "bench_chamfer", "bench_tables",
              "bench_memory")
START, END = "<!-- benchmarks -->", "<!-- /benchmarks -->"


def run_one(name: str, quick: bool) -> tuple[list[dict], float, str]:
    cmd = [sys.executable, str(ROOT / "benchmarks" / f"{name}.py")] + (["--quick"] if quick else [])
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        return [], seconds, (proc.stderr or proc.stdout)[-2000:]
    lines = proc.stdout.splitlines()
    for k in reversed(range(len(lines))):  # the JSON list it printed last (on one line or indented)
        if lines[k].startswith("["):
            try:
                return json.loads("\n".join(lines[k:])), seconds, ""
            except ValueError:
                continue
    return [], seconds, f"no JSON list at the end of its output:\n{proc.stdout[-1000:]}"


def _value(f: dict) -> str:
    v = f["measured"]
    return f"{v:,.3g} {f['unit']}" if abs(v) < 1000 else f"{v:,.0f} {f['unit']}"


def table(figures: list[dict]) -> str:
    rows = ["| benchmark | measured | goal | met |", "|---|---|---|---|"]
    for f in figures:
        met = "yes" if f.get("met") else "**no**"
        rows.append(f"| {f['benchmark']} | {_value(f)} | {f['goal']} | {met} |")
    return "\n".join(rows)


def write_readme(path: Path, figures: list[dict], stamp: str) -> None:
    text = path.read_text()
    if START not in text or END not in text:
        raise SystemExit(f"{path}: no {START} ... {END} markers to put the table between")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    body = f"{START}\n{stamp}\n\n{table(figures)}\n{END}"
    path.write_text(head + body + tail)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="each benchmark's small, fast variant")
    ap.add_argument("--only", nargs="+", choices=BENCHMARKS)
    ap.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "latest.json"))
    ap.add_argument("--readme", help="rewrite the table between this file's benchmark markers")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from harness import provenance

    figures, failures, seconds = [], {}, {}
    for name in args.only or BENCHMARKS:
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        got, s, err = run_one(name, args.quick)
        seconds[name] = round(s, 1)
        if err:
            failures[name] = err
            print(f"[bench] {name} FAILED after {s:.0f} s:\n{err}", file=sys.stderr)
            continue
        for f in got:
            print(f"[bench] {f['benchmark']}: {_value(f)} (goal {f['goal']}: {'met' if f['met'] else 'NOT met'})",
                  file=sys.stderr)
        figures.extend({**f, "module": name} for f in got)
    if args.only and Path(args.out).is_file():  # a rerun of some: the others' figures kept, in order
        old = json.loads(Path(args.out).read_text())
        mine = {f["benchmark"] for f in figures}
        rerun = set(args.only)
        kept = [f for f in old.get("figures", []) if f["benchmark"] not in mine
                and f.get("module") not in rerun]
        figures = sorted(kept + figures, key=lambda f: BENCHMARKS.index(f["module"]) if f.get("module") in BENCHMARKS
                         else len(BENCHMARKS))
        seconds = {**old.get("seconds", {}), **seconds}
    prov = provenance.collect()
    out = {"quick": args.quick, "created": time.time(), "seconds": seconds, "figures": figures,
           "failures": failures, "provenance": {k: prov.get(k) for k in ("git", "cpu", "cpus", "platform", "machine", "python")}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, default=str) + "\n")
    print(table(figures))
    if args.readme:
        cpu = prov.get("cpu") or {}
        git = (prov.get("git") or {}).get("sha", "?")[:7]
        stamp = (f"Measured {time.strftime('%Y-%m-%d', time.gmtime())} at git {git} on "
                 f"{prov.get('cpus', '?')} cores ({cpu.get('model', 'this machine')}); `make bench`"
                 + (" --quick" if args.quick else "") + ".")
        write_readme(Path(args.readme), figures, stamp)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
