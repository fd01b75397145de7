"""The `harness` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from harness.core.errors import HarnessError


def _cmd_run(args) -> int:
    from harness.runner import RunOptions, run
    from harness.show import format_runs

    opts = RunOptions(suite=args.suite, profile=args.profile, executor=args.executor, workers=args.workers,
                      out=Path(args.out) if args.out else None, results_dir=Path(args.results_dir),
                      argv=tuple(sys.argv), quiet=args.quiet, skip_unavailable=args.skip_unavailable,
                      cache_dir=Path(args.cache_dir), extend=args.extend, record=args.record, i3d=args.i3d,
                      address=args.address)
    if args.address and args.executor != "ray":
        raise HarnessError(f"--address is for --executor ray (got --executor {args.executor})")
    summary = run(opts)
    print(f"run folder: {summary.run_dir}")
    print(f"units: {summary.total} ({summary.skipped} found already logged, {summary.ran} run now) "
          f"in {summary.wall_s:.1f} s")
    print(format_runs([summary.run_dir]))
    if summary.errors:
        print(f"{len(summary.errors)} unit(s) raised and stay pending (see {summary.run_dir}/errors.jsonl); "
              "run the same command again to retry them", file=sys.stderr)
        return 1
    return 0


def _cmd_plan(args) -> int:
    import json
    import os

    from harness.cost import Cluster, estimate, format_estimate, measure, to_json
    from harness.runner import RunOptions, plan

    cluster = Cluster(nodes=args.nodes, cpus_per_node=args.cpus_per_node or os.cpu_count() or 1,
                      gpus_per_node=args.gpus_per_node, gpu_tflops=args.gpu_tflops)
    p = plan(RunOptions(suite=args.suite, profile=args.profile, skip_unavailable=True, cache_dir=Path(args.cache_dir)))
    e = estimate(p, measure([Path(x) for x in args.timings_from], args.cpu_gflops), cluster)
    print(json.dumps(to_json(e), indent=2) if args.json else format_estimate(e))
    return 0


def _cmd_list(args) -> int:
    from harness.catalog import METHODS, SUITES, TASKS

    if args.what == "methods":
        for name in METHODS.names():
            cls = METHODS.get(name)
            extra = f"  (stand-in for {cls.stand_in_for})" if cls.stand_in_for else ""
            extra += "  (reads privileged simulator state)" if cls.privileged else ""
            print(f"{name:24s} capabilities: {', '.join(sorted(cls.capabilities))}{extra}")
    elif args.what == "tasks":
        print(f"{'task':32s} {'simulator':10s} {'robot':8s} {'horizon':>7s}  {'regimes':18s} instruction")
        for name in TASKS.names():
            d = TASKS.get(name).describe()
            print(f"{name:32s} {d['simulator']:10s} {d['robot']:8s} {d['horizon']:>7d}  "
                  f"{','.join(d['regimes']):18s} {d['instruction']}")
    elif args.what == "corpora":
        from harness.catalog import CORPORA
        from harness.corpus import load_corpus

        for name in CORPORA.names():
            spec = load_corpus(Path(CORPORA.get(name)))
            print(f"{name:24s} v{spec.version}  {spec.clips} clips a source: "
                  f"{', '.join(s.label for s in spec.sources)}")
    else:
        from harness.suite import load_suite

        for name in SUITES.names():
            spec = load_suite(Path(SUITES.get(name)))
            print(f"{name:16s} v{spec.version}  profiles: {', '.join(spec.profiles) or '-'}  {spec.description}")
    from harness.catalog import CORPORA

    registry = {"methods": METHODS, "tasks": TASKS, "suites": SUITES, "corpora": CORPORA}[args.what]
    for problem in registry.plugin_problems:
        print(f"harness: warning: {problem}", file=sys.stderr)
    return 0


def _cmd_show(args) -> int:
    from harness.show import format_runs

    dirs = [_run_dir(r, args.results_dir) for r in args.runs]
    print(format_runs(dirs))
    return 0


def _cmd_ingest_trials(args) -> int:
    from harness.trials import ingest_command

    return ingest_command(Path(args.csv), Path(args.out))


def _cmd_view(args) -> int:
    from harness.recording import view_command

    return view_command(_run_dir(args.run, args.results_dir), args.episode, spawn=not args.no_viewer)


def _run_dir(name: str, results_dir: str) -> Path:
    p = Path(name)
    if p.is_dir():
        return p
    q = Path(results_dir) / name
    if q.is_dir():
        return q
    import difflib

    root = Path(results_dir)
    known = sorted(x.name for x in root.iterdir() if x.is_dir()) if root.is_dir() else []
    near = difflib.get_close_matches(name, known, n=3)
    raise HarnessError(f"no run folder {name!r} (looked in . and {results_dir})"
                       + (f"; did you mean {', '.join(near)}?" if near else ""))


def _cmd_tables(args) -> int:
    from harness.tables.base import Rendered
    from harness.tables.generate import write_tables

    report = write_tables(args.source or ["paper"], Path(args.out), results_dir=Path(args.results_dir))
    for source, item in report:
        if isinstance(item, Rendered):
            print(f"[{source}] wrote {item.name}.tex and {item.name}.md")
        else:
            print(f"[{source}] skipped {item.name}: {item.reason}")
    return 0


def _cmd_audit(args) -> int:
    from harness.audit import audit, format_verdicts
    from harness.results import load_source

    verdicts = audit(load_source(args.source, Path(args.results_dir)))
    print(format_verdicts(verdicts))
    return 1 if args.strict and any(v.consistent is False for v in verdicts) else 0


def _cmd_check(args) -> int:
    from harness.check import compare_runs, format_checks, reference_for, update_reference

    run_dir = _run_dir(args.run, args.results_dir)
    against = Path(args.against) if args.against else None
    if against is None:
        import json

        profile = json.loads((run_dir / "manifest.json").read_text())["profile"]
        against = Path("results/reference") / profile
    if args.update_reference:
        dest = update_reference(run_dir, against)
        print(f"reference updated: {dest} now holds {run_dir}'s manifest and episodes; commit it deliberately")
        return 0
    ref = reference_for(run_dir, against)
    checks = compare_runs(ref, run_dir)
    print(f"checking {run_dir} against {ref}")
    print(format_checks(checks))
    return 1 if any(c.regression for c in checks) else 0


def _cmd_regression(args) -> int:
    import tempfile

    from harness.regression import RegressionOptions, run_regression

    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="ci-runs-"))
    results = run_regression(RegressionOptions(out=out, suites=tuple(args.suite or ()), against=Path(args.against),
                                               cache_dir=Path(args.cache_dir), executor=args.executor,
                                               workers=args.workers))
    bad = [r.suite for r in results if r.failed]
    print(f"regression: {len(results)} suite(s) checked, {len(bad)} failed" + (f": {', '.join(bad)}" if bad else ""))
    return 1 if bad else 0


def _cmd_compare(args) -> int:
    from harness.compare import compare, format_compare

    print(format_compare(compare(_run_dir(args.run, args.results_dir), args.against)))
    return 0


def _cmd_preview(args) -> int:
    from harness.catalog import TASK_GROUPS, TASKS
    from harness.preview import preview_regimes

    names = [t for n in (args.tasks or ["sim15/seen"]) for t in TASK_GROUPS.get(n, [n])]
    for n in names:
        TASKS.get(n)  # unknown names fail here, with near matches
    out = Path(args.out) / "artifacts" / "regimes"
    for path in preview_regimes(names, out, seed=args.seed):
        print(f"wrote {path}")
    return 0


def _cmd_demos(args) -> int:
    from harness.catalog import TASKS
    from tasks.demos import DemoConfig, record_demos

    cfg = DemoConfig(task=args.task, n=args.n, robot=args.robot, seed_start=args.seed_start, codec=args.codec)
    r = record_demos(cfg, TASKS.get(args.task), Path(args.out), progress=lambda m: print(m, file=sys.stderr))
    print(f"{args.out}: {r['episodes']} episodes ({r['frames']} frames) in {r['wall_s']:.0f} s; "
          f"{r['failures']} expert failures logged in meta/failures.jsonl")
    return 0


def _cmd_serve(args) -> int:
    import json
    import os

    from harness.serve import TOKEN_ENV, ServeOptions, serve

    try:
        overlay = json.loads(args.config) if args.config else {}
    except json.JSONDecodeError as e:
        raise HarnessError(f"--config {args.config!r} is not JSON: {e}") from None
    keys = dict(kv.split("=", 1) for kv in args.obs_key or [] if "=" in kv)
    if len(keys) != len(args.obs_key or []):
        raise HarnessError("--obs-key takes FIELD=KEY, e.g. --obs-key rgb=observation/exterior_image_1_left")
    serve(ServeOptions(method=args.method, checkpoint=Path(args.checkpoint) if args.checkpoint else None,
                       task=args.task, host=args.host, port=args.port,
                       token=args.token or os.environ.get(TOKEN_ENV) or None, config=overlay, obs_keys=keys,
                       seed=args.seed))
    return 0


def _cmd_report(args) -> int:
    from harness.report import report_command

    return report_command(_run_dir(args.run, args.results_dir), Path(args.out) if args.out else None, args.episodes)


def _cmd_doctor(args) -> int:
    from harness.doctor import doctor

    return doctor()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="harness", description="PointAction evaluation harness")
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("run", help="run a suite (resumes a run folder that already has episodes)")
    r.add_argument("--suite", required=True, help="a registered suite name or a suite YAML path")
    r.add_argument("--profile", help="ci | demo | small | paper (default: the suite's default_profile)")
    r.add_argument("--executor", default="local",
                   help="local (in process) | process (worker pool) | ray (Ray tasks; the [ray] extra)")
    r.add_argument("--workers", type=int, default=2,
                   help="worker processes for --executor process; CPUs of the local Ray instance for --executor ray")
    r.add_argument("--address", help="--executor ray: the cluster to join (auto | ray://HEAD:10001); "
                                     "default: start a local Ray instance")
    r.add_argument("--out", help="run folder (default: <results-dir>/<suite>-<profile>-<hash>)")
    r.add_argument("--results-dir", default="results/runs")
    r.add_argument("--quiet", action="store_true")
    r.add_argument("--cache-dir", default="results/cache",
                   help="demos and trained parts, shared between runs by content hash (safe to delete)")
    r.add_argument("--skip-unavailable", action="store_true",
                   help="go on without tasks this machine cannot run (e.g. RoboCasa without its assets)")
    r.add_argument("--extend", action="store_true",
                   help="grow the --out run with the units an edited suite file adds (e.g. new methods), "
                        "keeping every episode it logged; refused if a logged unit is not in the new plan")
    r.add_argument("--record", action="store_true",
                   help="write a rerun recording (.rrd) of each unit run to RUN/artifacts/recordings/ "
                        "(first frame, predicted RGB + XYZ rollout, robot mask, chunk, executed path); "
                        "open one with `harness view RUN [UNIT]`")
    r.add_argument("--i3d", help="the standard TorchScript I3D (i3d_torchscript.pt) for FVD in world-model suites "
                                 "(default: $HARNESS_I3D); without one FVD is missing, never another network's")
    r.set_defaults(fn=_cmd_run)

    pl = sub.add_parser("plan", help="what a suite at a profile will cost (units, CPU/GPU-hours, disk, wall time), "
                                     "estimated from stored runs' timings, before launching it")
    pl.add_argument("--suite", required=True, help="a registered suite name or a suite YAML path")
    pl.add_argument("--profile", help="ci | demo | small | paper (default: the suite's default_profile)")
    pl.add_argument("--nodes", type=int, default=1)
    pl.add_argument("--cpus-per-node", type=int, help="default: this machine's CPU count")
    pl.add_argument("--gpus-per-node", type=int, default=0)
    pl.add_argument("--gpu-tflops", type=float, default=400.0,
                    help="TFLOP/s one GPU sustains on the networks' work (an assumption; default 400, about 40%% "
                         "of an H100's dense bf16)")
    pl.add_argument("--timings-from", nargs="+", default=["results"],
                    help="folders searched for stored runs whose timings the estimate is made from (default: results)")
    pl.add_argument("--cpu-gflops", type=float,
                    help="one-thread float32 GFLOP/s of the machine the stored timings were measured on "
                         "(default: this machine's, measured in half a second)")
    pl.add_argument("--cache-dir", default="results/cache")
    pl.add_argument("--json", action="store_true", help="the estimate as JSON")
    pl.set_defaults(fn=_cmd_plan)

    ls = sub.add_parser("list", help="list registered methods, tasks, suites or corpora")
    ls.add_argument("what", choices=["methods", "tasks", "suites", "corpora"])
    ls.set_defaults(fn=_cmd_list)

    g = sub.add_parser("ingest-trials", help="log real-robot trials from an operator's CSV into a run folder "
                                             "(columns arm, task, method, trial, success; see docs/real-replay.md)")
    g.add_argument("csv", help="the trial log: one row per trial")
    g.add_argument("--out", required=True, help="the run folder (created, or extended with the CSV's new rows)")
    g.set_defaults(fn=_cmd_ingest_trials)
    v = sub.add_parser("view", help="open a unit's rerun recording (made by `harness run --record`)")
    v.add_argument("run", help="a run folder or run id under --results-dir")
    v.add_argument("episode", nargs="?", help="a unit id or its unique prefix (default: the first recorded)")
    v.add_argument("--results-dir", default="results/runs")
    v.add_argument("--no-viewer", action="store_true", help="print the recording's path instead of opening it")
    v.set_defaults(fn=_cmd_view)
    s = sub.add_parser("show", help="per-cell success table with Wilson 95%% intervals")
    s.add_argument("runs", nargs="+", help="run folders or run ids under --results-dir")
    s.add_argument("--results-dir", default="results/runs")
    s.set_defaults(fn=_cmd_show)

    t = sub.add_parser("tables", help="write the paper's tables (LaTeX + Markdown) from results")
    t.add_argument("--source", nargs="+", help="paper | latest | RUN ... (default: paper)")
    t.add_argument("--out", default="paper_tables")
    t.add_argument("--results-dir", default="results/runs")
    t.set_defaults(fn=_cmd_tables)

    a = sub.add_parser("audit", help="check the paper's prose claims against its tables")
    a.add_argument("--source", default="paper", help="paper | latest | RUN (default: paper)")
    a.add_argument("--results-dir", default="results/runs")
    a.add_argument("--strict", action="store_true", help="exit 1 when a claim is inconsistent")
    a.set_defaults(fn=_cmd_audit)

    c = sub.add_parser("check", help="regression check of a run against a reference run")
    c.add_argument("run", help="run folder or run id")
    c.add_argument("--against", help="reference folder (default: results/reference/<profile>)")
    c.add_argument("--update-reference", action="store_true",
                   help="copy this run into the reference folder instead of checking (deliberate)")
    c.add_argument("--results-dir", default="results/runs")
    c.set_defaults(fn=_cmd_check)

    rg = sub.add_parser("regression", help="run every suite's ci profile and check it against its reference (CI)")
    rg.add_argument("--suite", action="append",
                    help="only this suite (repeatable; default: every suite with a ci profile)")
    rg.add_argument("--against", default="results/reference/ci")
    rg.add_argument("--out", help="where the runs go (default: a new temporary folder)")
    rg.add_argument("--cache-dir", default="results/cache")
    rg.add_argument("--executor", default="process", help="process (default) | local")
    rg.add_argument("--workers", type=int, default=2)
    rg.set_defaults(fn=_cmd_regression)

    cp = sub.add_parser("compare", help="each cell of a run beside the paper's, with intervals")
    cp.add_argument("run", help="run folder or run id")
    cp.add_argument("--against", default="paper", choices=["paper"])
    cp.add_argument("--results-dir", default="results/runs")
    cp.set_defaults(fn=_cmd_compare)

    pv = sub.add_parser("preview-regimes", help="save id | ood-env pictures per task under RUN/artifacts/regimes")
    pv.add_argument("--tasks", nargs="+", help="tasks or groups (default: sim15/seen)")
    pv.add_argument("--out", required=True, help="a run folder (pictures go to its artifacts/regimes/)")
    pv.add_argument("--seed", type=int, default=100000)
    pv.set_defaults(fn=_cmd_preview)

    dm = sub.add_parser("demos", help="record expert demos as a LeRobot v3 dataset (+ lossless depth/masks)")
    dm.add_argument("--task", required=True)
    dm.add_argument("--n", type=int, default=100)
    dm.add_argument("--robot", help="default: the task's robot")
    dm.add_argument("--out", required=True)
    dm.add_argument("--seed-start", type=int, default=0, help="first training seed (test seeds start at 100000)")
    dm.add_argument("--codec", choices=["av1", "h264", "mp4v"], default="av1",
                    help="video codec (default av1, what LeRobot writes; mp4v is what the training cache records)")
    dm.set_defaults(fn=_cmd_demos)

    sv = sub.add_parser("serve", help="serve a policy over openpi's websocket protocol (docs/remote.md)")
    sv.add_argument("method", help="a registered method")
    sv.add_argument("--checkpoint", help="a run's trained folder (RUN/artifacts/train-<id>/); none for untrained methods")
    sv.add_argument("--task", help="the task whose TaskSpec the policy is made for (default: the checkpoint's)")
    sv.add_argument("--host", default="127.0.0.1", help="bind address; anything but loopback needs --token")
    sv.add_argument("--port", type=int, default=8000)
    sv.add_argument("--token", help="clients must send it as openpi's api_key (default: $HARNESS_SERVE_TOKEN)")
    sv.add_argument("--config", help="JSON overlay on the method's config, e.g. '{\"chunk\": 4}'")
    sv.add_argument("--obs-key", action="append", metavar="FIELD=KEY",
                    help="the request key of an Observation field (repeatable; default: openpi's LIBERO keys)")
    sv.add_argument("--seed", type=int, default=100000, help="the i-th policy made draws from seed + i")
    sv.set_defaults(fn=_cmd_serve)

    rp = sub.add_parser("report", help="write a self-contained HTML page of a run: tables, success charts with "
                                       "95%% intervals, 4D metrics, recorded frames, provenance")
    rp.add_argument("run", help="a run folder or run id under --results-dir")
    rp.add_argument("--out", help="the page (default: RUN/report/index.html; a folder gets index.html)")
    rp.add_argument("--results-dir", default="results/runs")
    rp.add_argument("--episodes", type=int, default=4, help="recorded episodes in the frame strip (default 4)")
    rp.set_defaults(fn=_cmd_report)

    d = sub.add_parser("doctor", help="check simulators, rendering and torch on this machine")
    d.set_defaults(fn=_cmd_doctor)
    return p


def main(argv: list[str] | None = None) -> int:
    import warnings

    from harness.core.registry import PluginWarning

    warnings.simplefilter("ignore", PluginWarning)  # `harness list` names them, once, without a traceback line
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except HarnessError as e:
        print(f"harness: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("harness: interrupted; finished units are logged, run the same command to resume",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
