"""`harness report RUN`: one self-contained static HTML page per run folder.

The page holds the run's summary, the per-cell success table (as `harness show`) with a bar chart per task
(a cluster per regime, a bar per method, Wilson 95 % whiskers), the paper tables the run can fill (as
`harness tables` renders them), the 4D metrics of world-model runs (table and charts, with the blank-rollout
floor), every other logged metric, a strip of predicted-against-recorded frames and end-effector paths for a
few recorded episodes (`harness run --record`), and the provenance (the manifest: suite, profile, git,
packages, command, seeds, methods; the invocations; errors).

Self-contained: no script, no stylesheet or font from elsewhere, no network; charts are inline SVG, frames are
PNG data: URIs (harness/report_charts.py). Run files are untrusted input: every string from them is escaped.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from harness.core.errors import HarnessError
from harness.report_charts import Bar, Group, bar_chart, esc, img_tag, legend, path_plot
from harness.store import EPISODES, ERRORS, INVOCATIONS, MANIFEST, MANIFESTS, TRAININGS

REPORT_DIR = "report"
DEFAULT_EPISODES = 4
STRIP_FRAMES = 8  # frames a row of the strip shows, spread over the episode
# 4D metrics: which way is better (the chart's caption says so)
HIGHER_IS_BETTER = {"psnr": True, "ssim": True, "delta1": True, "absrel": False, "chamfer_l1": False, "fvd": False}
Z95 = 1.959963984540054


def default_out(run_dir: Path) -> Path:
    return Path(run_dir) / REPORT_DIR / "index.html"


def check_run_dir(run_dir: Path) -> Path:
    """A folder `harness run` wrote: a manifest and an episode log. Anything else is refused, naming the
    folder and what to give instead."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise HarnessError(f"{run_dir}: no such run folder; give a folder `harness run` wrote "
                           f"(results/runs/<run_id>, or its --out)")
    missing = [n for n in (MANIFEST, EPISODES) if not (run_dir / n).is_file()]
    if missing:
        hint = ""
        if (run_dir / "cells.jsonl").is_file():
            hint = "; it holds published cells, not episodes: render those with `harness tables --source ...`"
        raise HarnessError(f"{run_dir}: not a run folder, it has no {' and no '.join(missing)}{hint}; give a "
                           f"folder `harness run` wrote (results/runs/<run_id>, or its --out), or restore the "
                           f"missing file from git")
    return run_dir


# --- data --------------------------------------------------------------------------------------------------


@dataclass
class RunData:
    run_dir: Path
    manifest: dict
    records: object  # pandas DataFrame of episodes (harness.store.load_runs)
    success: object  # harness.show.cell_table
    world: object  # harness.show.world_table
    cells: object  # harness.results ResultSet cells
    rendered: list  # harness.tables build_all items
    errors: list[dict]
    invocations: list[dict]
    old_manifests: int
    trainings: int
    labels: list[str]  # in the manifest's method order, then any others the records name


def load_run(run_dir: Path) -> RunData:
    from harness.results import load_source
    from harness.show import cell_table, world_table
    from harness.store import load_runs, read_jsonl, read_manifest
    from harness.tables.generate import build_all

    run_dir = check_run_dir(run_dir)
    manifest = read_manifest(run_dir / MANIFEST)
    records = load_runs([run_dir])
    rs = load_source(str(run_dir))
    success = cell_table([run_dir])
    world = world_table([run_dir])
    rendered = build_all(rs)
    labels = []
    for m in _list(manifest.get("methods")):
        if isinstance(m, dict) and isinstance(m.get("label"), str) and m["label"] not in labels:
            labels.append(m["label"])
    for lab in records["label"].tolist() if len(records) else []:
        if lab not in labels:
            labels.append(lab)
    old = read_jsonl(run_dir / MANIFESTS) if (run_dir / MANIFESTS).is_file() else []
    return RunData(run_dir=run_dir, manifest=manifest, records=records, success=success, world=world,
                   cells=rs.cells, rendered=rendered, errors=read_jsonl(run_dir / ERRORS),
                   invocations=read_jsonl(run_dir / INVOCATIONS), old_manifests=len(old),
                   trainings=len(read_jsonl(run_dir / TRAININGS)), labels=labels)


# --- small HTML pieces -------------------------------------------------------------------------------------


def _table(head: list[str], rows: list[list[str]], cls: str = "", raw: bool = False) -> str:
    """An HTML table; cells are escaped unless `raw` (then the caller escaped them)."""
    cell = (lambda x: x) if raw else esc
    out = [f'<table class="{cls}"><thead><tr>' + "".join(f"<th>{cell(h)}</th>" for h in head) + "</tr></thead><tbody>"]
    out += ["<tr>" + "".join(f"<td>{cell(c)}</td>" for c in r) + "</tr>" for r in rows]
    return "".join(out) + "</tbody></table>"


def _inline_md(text: str) -> str:
    """Escape, then the Markdown the table modules write inline: **bold**, *italic*, `code`."""
    s = esc(text)
    s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
    s = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", s)
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", s)


def markdown_html(md: str) -> str:
    """The Markdown of a rendered table (harness/tables: paragraphs and pipe tables) as HTML."""
    out, para, rows = [], [], []

    def cells(line: str) -> list[str]:
        inner = line.strip()[1:-1] if line.strip().endswith("|") else line.strip()[1:]
        return [c.strip().replace("&#124;", "|") for c in inner.split("|")]

    def flush() -> None:
        if para:
            out.append("<p>" + _inline_md(" ".join(para)) + "</p>")
            para.clear()
        if rows:
            body = [r for r in rows[1:] if not all(re.fullmatch(r":?-{3,}:?", c) for c in r)]
            out.append(_table([_inline_md(c) for c in rows[0]], [[_inline_md(c) for c in r] for r in body],
                              "md", raw=True))
            rows.clear()

    for line in md.splitlines():
        if line.strip().startswith("|"):
            if para:
                flush()
            rows.append(cells(line))
        elif not line.strip():
            flush()
        else:
            if rows:
                flush()
            para.append(line.strip())
    flush()
    return "".join(out)


def _num(x, digits: int) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "-"
    return "-" if not math.isfinite(v) else f"{v:.{digits}f}"


def _when(t) -> str:
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        return "-" if t is None else str(t)
    try:
        return datetime.fromtimestamp(t, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    except (OverflowError, OSError, ValueError):
        return str(t)


def _list(x) -> list:
    """A manifest field that should be a list (run files are untrusted: anything else counts as empty)."""
    return x if isinstance(x, list) else []


def _json(x) -> str:
    try:
        return json.dumps(x, sort_keys=True, ensure_ascii=False, default=str)
    except (TypeError, ValueError, RecursionError):
        return repr(x)


def _command(cmd) -> str:
    if isinstance(cmd, list) and all(isinstance(c, str) for c in cmd):
        return shlex.join(cmd)
    return "-" if cmd is None else _json(cmd)


# --- sections ----------------------------------------------------------------------------------------------


def _summary(d: RunData) -> str:
    m, df = d.manifest, d.records
    n = len(df)
    scored = int(df["success"].notna().sum()) if n and "success" in df else 0
    won = int(df.loc[df["success"].notna(), "success"].astype(bool).sum()) if scored else 0
    rows = [["run id", m.get("run_id", d.run_dir.name)], ["folder", str(d.run_dir)],
            ["suite", f"{m.get('suite', '-')} (version {m.get('suite_version', '-')})"],
            ["profile", m.get("profile", "-")], ["capability", m.get("capability", "-")],
            ["created", _when(m.get("created"))],
            ["episodes logged", f"{n} of {m.get('units', '?')} planned units"
             + (f"; {won}/{scored} successes where scored" if scored else "")]]
    if d.errors:
        rows.append(["pending", f"{len(d.errors)} unit(s) raised and are pending ({ERRORS}); the same command "
                                f"again retries them"])
    if n and "failure" in df:
        reasons = df["failure"].dropna().astype(str).value_counts()
        if len(reasons):
            rows.append(["failures", ", ".join(f"{k}: {v}" for k, v in reasons.items())])
    git = (m.get("provenance") or {}).get("git") if isinstance(m.get("provenance"), dict) else None
    if isinstance(git, dict):
        rows.append(["git", f"{git.get('sha', '-')}" + (" (dirty tree)" if git.get("dirty") else "")])
    return _table(["", ""], rows, "kv")


def _success_section(d: RunData) -> str:
    from harness.tables.base import marked_label

    t = d.success
    if not len(d.records):
        return "<p>No episodes logged yet: run (or resume) the suite, then write the report again.</p>"
    if t.empty:
        return ("<p>No success cells: this run's episodes are not scored by success (a world-model or "
                "replay run); see the metrics below.</p>")
    series = {lab: i for i, lab in enumerate(d.labels)}
    charts = []
    for task in dict.fromkeys(t["task"]):
        tt = t[t["task"] == task]
        groups = []
        for regime in dict.fromkeys(tt["regime"]):
            g = tt[tt["regime"] == regime]
            by = {r.label: r for r in g.itertuples()}
            bars = [Bar(series.get(lab, len(series)), marked_label(r.method, lab), float(r.success_rate),
                        float(r.ci_low), float(r.ci_high), f"{int(r.successes)}/{int(r.n)}")
                    for lab, r in sorted(by.items(), key=lambda kv: series.get(kv[0], len(series)))]
            groups.append(Group(str(regime), bars))
        charts.append(bar_chart(f"{task}: success rate", groups, percent=True, y_label="success"))
    names = [marked_label(_method_of(d, lab), lab) for lab in d.labels]
    rows = [[marked_label(r.method, r.label), r.task, r.regime, str(int(r.n)),
             f"{100 * r.success_rate:.1f}% ({int(r.successes)}/{int(r.n)})",
             f"[{100 * r.ci_low:.1f}, {100 * r.ci_high:.1f}]", _num(r.mean_steps, 0)] for r in t.itertuples()]
    table = _table(["method", "task", "regime", "n", "success", "95% CI (Wilson)", "mean steps"], rows, "cells")
    return ("<p>Bars: success rate per method in each regime; whiskers: Wilson 95 % intervals (hover a bar for "
            "its counts).</p>" + legend(names) + '<div class="charts">' + "".join(charts) + "</div>"
            + "<h3>Per cell (as <code>harness show</code>)</h3>" + table)


def _method_of(d: RunData, label: str) -> str:
    df = d.records
    if len(df) and "method" in df:
        m = df.loc[df["label"] == label, "method"]
        if len(m):
            return str(m.iloc[0])
    for m in _list(d.manifest.get("methods")):
        if isinstance(m, dict) and m.get("label") == label:
            return str(m.get("method", label))
    return label


def _tables_section(d: RunData) -> str:
    from harness.tables.base import Rendered

    done = [it for it in d.rendered if isinstance(it, Rendered)]
    skipped = [it for it in d.rendered if not isinstance(it, Rendered)]
    out = []
    for it in done:
        out.append(f"<h3>{esc(it.name)}</h3>" + markdown_html(it.markdown))
        out += [f'<p class="note">{esc(n)}</p>' for n in it.notes]
    if not done:
        out.append("<p>None of the paper's tables can be filled from this run.</p>")
    if skipped:
        out.append('<p class="note">Not rendered from this run: '
                   + "; ".join(f"<b>{esc(s.name)}</b> ({esc(s.reason)})" for s in skipped) + ".</p>")
    return "".join(out)


def _metric_cells(d: RunData):
    c = d.cells
    if c is None or not len(c):
        return c
    return c[(c["metric"] != "success_rate") & ~c["metric"].astype(str).str.startswith("hparam/")]


def _world_section(d: RunData) -> str:
    from harness.show import WORLD_METRICS
    from harness.tables.base import marked_label

    w = d.world
    c = _metric_cells(d)
    rows = [[marked_label(r["method"], r["label"]), r["task"], r["regime"], str(int(r["n"]))]
            + [_num(r[m], dg) for m, dg in WORLD_METRICS.items()] for _, r in w.iterrows()]
    head = ["method", "task", "regime", "n"] + [f"{m} {'↑' if HIGHER_IS_BETTER[m] else '↓'}" for m in WORLD_METRICS]
    out = ["<p>Means over episodes (- : not produced, e.g. the depth metrics of an RGB-only model). Charts: a "
           "cluster per task and regime, a bar per method; whiskers: the mean's normal 95 % interval "
           "(1.96 standard errors over episodes); dashed line: the same metric of a blank rollout (mid-grey "
           "frames, every point at the scene's centre), what a collapsed model scores.</p>",
           _table(head, rows, "cells")]
    series = {lab: i for i, lab in enumerate(d.labels)}
    keyed = {}
    for r in c.itertuples():
        keyed[(r.label, r.task, r.regime, r.metric)] = r
    cells_keys = list(dict.fromkeys(zip(w["task"], w["regime"])))
    metrics = list(WORLD_METRICS) + (["fvd"] if (c["metric"] == "fvd").any() else [])
    charts = []
    for m in metrics:
        groups = []
        for task, regime in cells_keys:
            bars = []
            for lab in d.labels:
                r = keyed.get((lab, task, regime, m))
                if r is None:
                    if any(k[:3] == (lab, task, regime) for k in keyed):
                        bars.append(Bar(series[lab], lab, None))
                    continue
                v = float(r.value)
                sd = float(r.std) if r.std is not None and r.std == r.std else None
                half = Z95 * sd / math.sqrt(r.n) if sd is not None and r.n and r.n > 1 else None
                bars.append(Bar(series[lab], marked_label(r.method, lab), v, None if half is None else v - half,
                                None if half is None else v + half, f"n = {int(r.n)}"))
            floors = [float(keyed[k].value) for k in keyed if k[1:] == (task, regime, f"{m}_blank")]
            floor = sum(floors) / len(floors) if floors else None  # the same recordings: one value per cell
            if bars:
                groups.append(Group(f"{task}\n{regime}", bars, floor, "blank rollout"))
        if groups:
            better = "higher is better" if HIGHER_IS_BETTER.get(m, True) else "lower is better"
            charts.append(bar_chart(f"{m} ({better})", groups, digits=WORLD_METRICS.get(m, 2),
                                    y_max=1.0 if m in ("ssim", "delta1") else None))
    names = [marked_label(_method_of(d, lab), lab) for lab in d.labels]
    return (out[0] + legend(names) + '<div class="charts">' + "".join(charts) + "</div>"
            + "<h3>Per cell (as <code>harness show</code>)</h3>" + out[1])


def _other_metrics_section(d: RunData) -> str:
    from harness.show import WORLD_METRICS
    from harness.tables.base import marked_label

    c = _metric_cells(d)
    if c is None or not len(c):
        return ""
    shown = set(WORLD_METRICS) | {"fvd"} if not d.world.empty else set()
    c = c[~c["metric"].isin(shown)]
    if not len(c):
        return ""
    metrics = sorted(dict.fromkeys(c["metric"].astype(str)))
    keyed: dict[tuple, dict] = {}
    for r in c.itertuples():
        key = (str(r.label), str(r.task), str(r.regime))
        row = keyed.setdefault(key, {"method": r.method})
        sd = r.std if r.std is not None and r.std == r.std else None
        row[r.metric] = _num(r.value, 3) + (f" ± {sd:.3f}" if sd is not None else "") + f" (n={int(r.n)})"
    order = {lab: i for i, lab in enumerate(d.labels)}
    rows = [[marked_label(str(v["method"]), k[0]), k[1], k[2]] + [v.get(m, "-") for m in metrics]
            for k, v in sorted(keyed.items(), key=lambda kv: (kv[0][1], kv[0][2], order.get(kv[0][0], 1 << 30)))]
    return ("<h2 id=\"metrics\">Other logged metrics</h2><p>Means over the episodes that logged each metric, "
            "± the standard deviation over episodes.</p>" + _table(["method", "task", "regime"] + metrics, rows,
                                                                   "cells wide"))


def _pick_recordings(d: RunData, found: list[Path], n: int) -> list[Path]:
    """Up to n recordings, one method after another (in the suite's order), each method's first episodes first."""
    df = d.records
    by_unit = {p.stem: p for p in found}
    per_label: dict[str, list[Path]] = {}
    if len(df):
        for r in df.itertuples():
            if r.unit_id in by_unit:
                per_label.setdefault(r.label, []).append(by_unit.pop(r.unit_id))
    order = [lab for lab in d.labels if lab in per_label] + [lab for lab in per_label if lab not in d.labels]
    queues = [per_label[lab] for lab in order] + ([sorted(by_unit.values())] if by_unit else [])
    out: list[Path] = []
    while len(out) < n and any(queues):
        for q in queues:
            if q and len(out) < n:
                out.append(q.pop(0))
    return out


def _record_command(m: dict, out: str) -> list[str]:
    """The run's own command (from its manifest) into a new folder, with --record (and without --extend)."""
    cmd = m.get("command")
    if not (isinstance(cmd, list) and all(isinstance(c, str) for c in cmd) and "run" in cmd and "--suite" in cmd):
        cmd = [".venv/bin/harness", "run", "--suite", str(m.get("suite", "SUITE")), "--profile",
               str(m.get("profile", "PROFILE"))]
    cmd = [c for c in cmd if c not in ("--extend", "--record")]
    if "--out" in cmd and cmd.index("--out") + 1 < len(cmd):
        cmd[cmd.index("--out") + 1] = out
    else:
        cmd = [c for c in cmd if not c.startswith("--out=")] + ["--out", out]
    return cmd + ["--record"]


def _episodes_section(d: RunData, n: int) -> str:
    from harness.recording import RecordingError, recordings_dir
    from harness.report_frames import read_episode_frames

    rdir = recordings_dir(d.run_dir)
    found = sorted(rdir.glob("*.rrd")) if rdir.is_dir() else []
    m = d.manifest
    if not found:
        cmd = shlex.join(_record_command(m, f"{d.run_dir}-recorded"))
        return (f"<p>This run has no recordings ({esc(rdir)}/*.rrd): no frames to show. Record the episodes by "
                f"running the suite with <code>--record</code> into a new folder (a resumed run skips the "
                f"episodes already logged, so they would not be recorded):</p><pre>{esc(cmd)}</pre>"
                f"<p>then <code>harness report</code> that folder; <code>harness view RUN UNIT</code> opens one "
                f"recording in the rerun viewer.</p>")
    if n <= 0:
        return f"<p>{len(found)} recordings in {esc(rdir)}; none shown (<code>--episodes 0</code>).</p>"
    picked = _pick_recordings(d, found, n)
    by_unit = {}
    if len(d.records):
        by_unit = {r.unit_id: r for r in d.records.itertuples()}
    out = [f"<p>{len(picked)} of the run's {len(found)} recorded episodes (<code>--episodes N</code> shows more). "
           f"Top row: the frames the method predicted; below: the recorded frames at the same steps (world-model "
           f"episodes); right: the end-effector paths seen from above (solid: executed, dashed red: read off "
           f"the prediction, dotted blue: the first action chunk).</p>"]
    for p in picked:
        rec = by_unit.get(p.stem)
        try:
            fr = read_episode_frames(p, STRIP_FRAMES)
        except RecordingError as e:
            out.append(f'<div class="episode"><h3>{esc(p.stem)}</h3><p class="bad">{esc(e)}</p></div>')
            continue
        meta = fr.meta
        label = rec.label if rec is not None else meta.get("label", "")
        task = rec.task if rec is not None else meta.get("task", "")
        regime = rec.regime if rec is not None else "-"
        seed = rec.seed if rec is not None else meta.get("seed", "-")
        succ = rec.success if rec is not None else meta.get("success")
        outcome = ("success" if succ else "failure") if isinstance(succ, bool) else "not scored by success"
        if rec is not None and isinstance(getattr(rec, "failure", None), str):
            outcome += f" ({rec.failure})"
        head = (f'<h3>{esc(label or "-")} · {esc(task or "-")} · {esc(regime)} · seed {esc(seed)} · {esc(outcome)}</h3>'
                f'<p class="note">unit {esc(p.stem)}, {fr.frames} frames'
                + ("" if rec is not None else "; not in episodes.jsonl (the unit raised or was not logged)")
                + "</p>")
        rows = []
        if fr.first is not None:
            rows.append('<div class="row"><span class="rl">first frame</span>'
                        + img_tag(fr.first, f"{p.stem} first observed frame") + "</div>")
        for name, seq in (("predicted", fr.predicted), ("recorded", fr.truth)):
            if seq:
                rows.append(f'<div class="row"><span class="rl">{name}</span>' + "".join(
                    f'<figure>{img_tag(img, f"{p.stem} {name} frame {t}")}<figcaption>t={t}</figcaption></figure>'
                    for t, img in seq) + "</div>")
        if not fr.predicted and not fr.truth:
            rows.append('<p class="note">No predicted or recorded frames in this recording (a method that '
                        'predicts no video).</p>')
        side = path_plot(fr.paths, f"{p.stem} end-effector paths") if fr.paths else ""
        notes = "".join(f'<p class="bad">{esc(x)}</p>' for x in fr.notes)
        out.append(f'<div class="episode">{head}<div class="strip"><div>{"".join(rows)}</div>{side}</div>'
                   f"{notes}</div>")
    return "".join(out)


PROVENANCE_KEYS = ("cpu", "cpus", "gpus", "host", "machine", "platform", "python", "env")


def _provenance_section(d: RunData) -> str:
    m = d.manifest
    prov = m.get("provenance") if isinstance(m.get("provenance"), dict) else {}
    git = prov.get("git") if isinstance(prov.get("git"), dict) else {}
    seeds = m.get("seeds") if isinstance(m.get("seeds"), dict) else {}
    test = seeds.get("test")
    if isinstance(test, list) and test and all(isinstance(s, int) and not isinstance(s, bool) for s in test):
        contiguous = test == list(range(test[0], test[0] + len(test)))
        test_s = f"{test[0]}-{test[-1]} ({len(test)} seeds)" if contiguous and len(test) > 2 else _json(test)
    else:
        test_s = _json(test) if test is not None else "-"
    rows = [["suite", f"{m.get('suite', '-')} version {m.get('suite_version', '-')}"],
            ["suite file", m.get("suite_file", "-")], ["suite sha256", m.get("suite_sha256", "-")],
            ["profile", m.get("profile", "-")], ["command", _command(m.get("command"))],
            ["git commit", str(git.get("sha", "-")) + (" (uncommitted changes: dirty tree)" if git.get("dirty") else
                                                        " (clean tree)" if git.get("dirty") is False else "")],
            ["test seeds", test_s],
            ["seeds (other)", _json({k: v for k, v in seeds.items() if k != "test"})],
            ["tasks", ", ".join(map(str, _list(m.get("tasks")))) or "-"],
            ["regimes", ", ".join(map(str, _list(m.get("regimes")))) or "-"],
            ["executor", f"{m.get('executor', '-')} ({m.get('workers', '-')} workers)"],
            ["units", m.get("units", "-")], ["unit ids hash", m.get("unit_ids_hash", "-")],
            ["created", _when(m.get("created"))], ["schema", m.get("schema", "-")]]
    rows += [[k, v if isinstance(v, (str, int, float)) else _json(v)] for k, v in prov.items()
             if k in PROVENANCE_KEYS]
    if d.old_manifests:
        rows.append(["extended", f"grown with --extend; {d.old_manifests} earlier manifest(s) in {MANIFESTS}"])
    if d.trainings:
        rows.append(["training units", f"{d.trainings} ({TRAININGS})"])
    known = {"suite", "suite_version", "suite_file", "suite_sha256", "profile", "command", "provenance", "seeds",
             "tasks", "regimes", "executor", "workers", "units", "unit_ids_hash", "created", "schema", "methods",
             "suite_text", "training", "run_id", "capability"}
    rows += [[k, v if isinstance(v, str) else _json(v)] for k, v in m.items() if k not in known]
    out = [_table(["", ""], [[str(k), str(v)] for k, v in rows], "kv")]
    methods = [x for x in _list(m.get("methods")) if isinstance(x, dict)]
    if methods:
        out.append("<h3>Methods</h3>" + _table(["label", "method", "variant", "config"], [
            [str(x.get("label", "-")), str(x.get("method", "-")), str(x.get("variant") or "-"),
             _json(x.get("config", {}))] for x in methods], "cells"))
    if isinstance(m.get("training"), dict) and m["training"]:
        out.append("<h3>Training</h3>" + _table(["", ""], [[str(k), v if isinstance(v, str) else _json(v)]
                                                           for k, v in m["training"].items()], "kv"))
    packages = prov.get("packages")
    if isinstance(packages, dict) and packages:
        out.append("<h3>Packages</h3>" + _table(["package", "version"],
                                                [[str(k), str(v)] for k, v in sorted(packages.items())], "cells"))
    if d.invocations:
        out.append("<h3>Invocations</h3>" + _table(["time", "command", "git", "cwd"], [
            [_when(i.get("time")), _command(i.get("argv")),
             _json(i.get("git")) if i.get("git") is not None else "-", str(i.get("cwd", "-"))]
            for i in d.invocations], "cells"))
    if d.errors:
        out.append(f"<h3>Pending units ({ERRORS})</h3>" + _table(["unit", "label", "task", "error"], [
            [str(e.get("unit_id", "-")), str(e.get("label", "-")), str(e.get("task", "-")),
             str(e.get("error") or e.get("message") or _json(e))[:400]] for e in d.errors[:50]], "cells"))
    if isinstance(m.get("suite_text"), str):
        out.append("<h3>Suite file as run</h3><details open><summary>the suite YAML the manifest holds</summary>"
                   f"<pre>{esc(m['suite_text'])}</pre></details>")
    return "".join(out)


CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;max-width:1200px;padding:0 18px 40px;color:#222}
h1{font-size:22px;margin:18px 0 6px}h2{font-size:18px;border-bottom:1px solid #ddd;padding-bottom:3px;margin-top:28px}
h3{font-size:15px;margin:16px 0 6px}nav a{margin-right:12px}
table{border-collapse:collapse;margin:6px 0 12px;font-size:13px}th,td{border:1px solid #ddd;padding:3px 7px;text-align:left;vertical-align:top}
th{background:#f4f4f4}table.kv td:first-child{font-weight:600;white-space:nowrap}table.wide{display:block;overflow-x:auto}
td{word-break:break-word}pre{background:#f7f7f7;padding:8px;overflow-x:auto;font-size:12px}
.charts{display:flex;flex-wrap:wrap;gap:14px}svg.chart{background:#fff;border:1px solid #eee}
svg .ct{font-size:12px;font-weight:600}svg .tick,svg .gl,svg .na{font-size:10px;fill:#555}svg .grid{stroke:#eee}
svg .axis{stroke:#888}svg .ci{stroke:#111;stroke-width:1.2;fill:none}svg .floor{stroke:#111;stroke-dasharray:4 3;stroke-width:1.2}
svg .frame-box{fill:#fafafa;stroke:#ddd}
ul.legend{list-style:none;padding:0;display:flex;flex-wrap:wrap;gap:4px 16px;margin:6px 0}ul.legend li{display:flex;align-items:center;gap:5px}
.episode{border:1px solid #e3e3e3;padding:6px 10px;margin:10px 0}.strip{display:flex;gap:16px;align-items:flex-start;flex-wrap:wrap}
.row{display:flex;align-items:flex-end;gap:4px;margin:4px 0}.rl{width:90px;font-size:12px;color:#555}
figure{margin:0;text-align:center}figcaption{font-size:10px;color:#666}img.frame{image-rendering:pixelated;border:1px solid #ccc}
.note{color:#555;font-size:12px}.bad{color:#a00}code{background:#f3f3f3;padding:0 3px}
"""


def render(d: RunData, episodes: int = DEFAULT_EPISODES) -> str:
    run_id = d.manifest.get("run_id", d.run_dir.name)
    sections = [("summary", "Summary", _summary(d))]
    if not d.success.empty or d.world.empty:
        sections.append(("success", "Success rates", _success_section(d)))
    if not d.world.empty:
        sections.append(("world", "4D metrics (world model)", _world_section(d)))
    sections.append(("tables", "Paper tables from this run", _tables_section(d)))
    other = _other_metrics_section(d)
    sections.append(("episodes", "Recorded episodes", _episodes_section(d, episodes)))
    sections.append(("provenance", "Provenance", _provenance_section(d)))
    nav = "".join(f'<a href="#{sid}">{esc(title)}</a>' for sid, title, _ in sections)
    body = []
    for sid, title, html_ in sections:
        body.append(f'<section><h2 id="{sid}">{esc(title)}</h2>{html_}</section>')
        if sid == "tables" and other:
            body.append(f"<section>{other}</section>")
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; "
            "style-src 'unsafe-inline'\">"
            f"<title>Run report: {esc(run_id)}</title><style>{CSS}</style></head><body>"
            f"<h1>Run report: {esc(run_id)}</h1><p class=\"note\">Written by <code>harness report</code> on "
            f"{stamp} from {esc(d.run_dir)}. Self-contained: no scripts, no network.</p><nav>{nav}</nav>"
            + "".join(body) + "</body></html>\n")


def build_report(run_dir: Path, episodes: int = DEFAULT_EPISODES) -> str:
    """The report page of a run folder, as HTML text."""
    return render(load_run(Path(run_dir)), episodes)


def write_report(run_dir: Path, out: Path | None = None, episodes: int = DEFAULT_EPISODES) -> Path:
    """Write the page to `out` (a file, or a folder for its index.html; default RUN/report/index.html)."""
    run_dir = check_run_dir(Path(run_dir))
    if episodes < 0:
        raise HarnessError(f"--episodes {episodes}: give 0 or more episodes for the frame strip")
    text = build_report(run_dir, episodes)
    path = default_out(run_dir) if out is None else Path(out)
    if path.is_dir() or str(out).endswith(("/", "\\")):
        path = path / "index.html"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except OSError as e:
        raise HarnessError(f"cannot write the report to {path} ({e.strerror or e}); give another place with "
                           f"--out FILE.html") from None
    return path


def report_command(run_dir: Path, out: Path | None, episodes: int) -> int:
    t = time.perf_counter()
    path = write_report(run_dir, out, episodes)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB) in {time.perf_counter() - t:.1f} s")
    return 0
