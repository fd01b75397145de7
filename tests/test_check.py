"""`harness check` on synthetic runs: equal passes, a clear drop fails, a drop within noise passes;
pooled tests, Tarone's exclusion, the smallest detectable drop, metric tolerances and floors, the
"cannot detect a collapse" warnings, and that every committed ci reference detects a total collapse."""

import json
import math
import shutil
from pathlib import Path

import pytest

from harness import check
from harness.check import ALPHA, compare_runs, format_checks, holm, reference_for, update_reference
from harness.cli import main
from harness.core.errors import HarnessError
from harness.store import RunStore


def make_run(root, successes, n=20, profile="ci", version=1, metrics=None, label="M"):
    manifest = {"suite": "synthetic", "suite_version": version, "suite_sha256": "x", "profile": profile,
                "run_id": root.name}
    with RunStore.open(root, manifest, {}) as s:
        for i in range(n):
            rec = {"unit_id": f"{label}-{i}", "method": "m", "label": label, "variant": None, "task": "t",
                   "regime": "id", "seed": 100000 + i, "success": i < successes, "steps": 10,
                   "suite": "synthetic", "suite_version": version, "profile": profile}
            if metrics:
                rec["metrics"] = metrics
            s.append(rec)
    return root


def regressions(ref, new):
    return [c for c in compare_runs(ref, new) if c.regression]


def test_equal_runs_pass(tmp_path):
    assert not regressions(make_run(tmp_path / "ref", 18), make_run(tmp_path / "new", 18))


def test_clear_drop_fails(tmp_path):
    bad = regressions(make_run(tmp_path / "ref", 18), make_run(tmp_path / "new", 6))
    assert len(bad) == 1 and bad[0].p_value < 0.05 and "significantly lower" in bad[0].why


def test_drop_within_noise_passes(tmp_path):
    checks = compare_runs(make_run(tmp_path / "ref", 18), make_run(tmp_path / "new", 16))
    assert not any(c.regression for c in checks) and checks[0].p_value > 0.05




def test_refuses_other_profile_or_version(tmp_path):
    ref = make_run(tmp_path / "ref", 18)
    with pytest.raises(HarnessError, match="different profile"):
        compare_runs(ref, make_run(tmp_path / "small", 18, profile="small"))
    with pytest.raises(HarnessError, match="different suite_version"):
        compare_runs(ref, make_run(tmp_path / "v2", 18, version=2))


def test_cli_exit_codes_and_update_reference(tmp_path, capsys):
    new = make_run(tmp_path / "new", 18)
    refdir = tmp_path / "reference"
    assert main(["check", str(new), "--against", str(refdir)]) == 2  # no reference yet
    assert "--update-reference" in capsys.readouterr().err
    assert main(["check", str(new), "--against", str(refdir), "--update-reference"]) == 0
    assert reference_for(new, refdir) == refdir / "synthetic"
    assert main(["check", str(new), "--against", str(refdir)]) == 0
    drop = make_run(tmp_path / "drop", 4)
    assert main(["check", str(drop), "--against", str(refdir)]) == 1
    assert "REGRESSION" in capsys.readouterr().out
    # updating never happens implicitly: the failed check left the reference as it was
    recs = [json.loads(x) for x in (refdir / "synthetic" / "episodes.jsonl").read_text().splitlines()]
    assert sum(r["success"] for r in recs) == 18


def test_committed_ci_reference_matches_the_smoke_suite():
    """results/reference/ci/smoke was made from the current smoke suite file (same version and hash)."""
    from harness.catalog import SUITES
    from harness.suite import load_suite

    root = Path(__file__).resolve().parent.parent
    man = json.loads((root / "results" / "reference" / "ci" / "smoke" / "manifest.json").read_text())
    spec = load_suite(SUITES.get("smoke"))
    assert (man["suite"], man["suite_version"], man["suite_sha256"], man["profile"]) == \
        ("smoke", spec.version, spec.sha256, "ci")


# --- pooled tests, Tarone, power, metrics, warnings ---------------------------------------------

ROOT = Path(__file__).resolve().parent.parent
CI_REFS = ROOT / "results" / "reference" / "ci"


def make_cells(root, cells, profile="ci"):
    """A run from (label, task, successes, n, metrics or None) cells, one method entry per label."""
    manifest = {"suite": "synthetic", "suite_version": 1, "suite_sha256": "x", "profile": profile,
                "run_id": root.name}
    with RunStore.open(root, manifest, {}) as s:
        for label, task, k, n, metrics in cells:
            for i in range(n):
                rec = {"unit_id": f"{label}-{task}-{i}", "method": label.lower(), "label": label,
                       "variant": None, "task": task, "regime": "id", "seed": 100000 + i, "success": i < k,
                       "steps": 10, "suite": "synthetic", "suite_version": 1, "profile": profile}
                if metrics:
                    rec["metrics"] = metrics
                s.append(rec)
    return root


def test_pooled_test_detects_a_collapse_no_cell_test_can(tmp_path):
    tasks = [f"t{i}" for i in range(10)]
    ref = make_cells(tmp_path / "ref", [("E", t, 1, 1, None) for t in tasks])
    new = make_cells(tmp_path / "new", [("E", t, 0, 1, None) for t in tasks])
    checks = compare_runs(ref, new)
    cells = [c for c in checks if not c.pooled_cells]
    (pooled,) = [c for c in checks if c.pooled_cells]
    assert len(cells) == 10 and not any(c.in_family or c.regression or c.detects_collapse for c in cells)
    assert all("cannot detect a collapse (100% of 1 -> 0% of 1 has p = 0.5)" in c.detectable for c in cells)
    assert pooled.pooled_cells == 10 and pooled.regression and pooled.detects_collapse
    assert pooled.p_value == pytest.approx(1 / math.comb(20, 10))
    out = format_checks(checks)
    assert "[pooled over 10 cells]" in out and "only its pooled test over 10 cells can" in out
    assert "10 left out as unable to detect a collapse" in out and "WARNING" not in out


def test_smallest_detectable_drop_is_the_fisher_tests(tmp_path):
    """Two cells of 5/5 and their pooled test: m = 3, so every test must reach alpha / 3."""
    from scipy.stats import fisher_exact

    ref = make_cells(tmp_path / "ref", [("E", "a", 5, 5, None), ("E", "b", 5, 5, None)])
    checks = compare_runs(ref, make_cells(tmp_path / "new", [("E", "a", 5, 5, None), ("E", "b", 5, 5, None)]))
    level = ALPHA / 3
    # by hand: with 5 of 5 in the reference, 0 of 5 has p = 1 / C(10, 5); 1 of 5 has p = 6 / C(10, 5)
    p0, p1 = (fisher_exact([[k, 5 - k], [5, 0]], alternative="less")[1] for k in (0, 1))
    assert p0 == pytest.approx(1 / math.comb(10, 5)) and p0 <= level
    assert p1 == pytest.approx(6 / math.comb(10, 5)) and p1 > level
    cell = checks[0]
    assert cell.detectable == "detects a drop to <= 0% (from 100%, -100 pp)"
    # the pooled test (10/10): the largest k' with p <= alpha / 3, found here by scipy directly
    k = max(k for k in range(11) if fisher_exact([[k, 10 - k], [10, 0]], alternative="less")[1] <= level)
    assert fisher_exact([[k + 1, 9 - k], [10, 0]], alternative="less")[1] > level
    (pooled,) = [c for c in checks if c.pooled_cells]
    assert pooled.detectable == f"detects a drop to <= {10 * k}% (from 100%, -{100 - 10 * k} pp)"


def test_untestable_cells_are_left_out_of_the_holm_family(tmp_path):
    """20/20 -> 15/20 has p = 0.024: significant among m = 1, not at Holm's alpha / 3 had the two
    1-episode methods (p = 0.5 even at a collapse) been counted."""
    ref = make_cells(tmp_path / "ref", [("A", "t", 20, 20, None), ("B", "t", 1, 1, None), ("C", "t", 1, 1, None)])
    new = make_cells(tmp_path / "new", [("A", "t", 15, 20, None), ("B", "t", 1, 1, None), ("C", "t", 0, 1, None)])
    checks = compare_runs(ref, new)
    a, b, c = checks
    assert ALPHA / 3 < a.p_value <= ALPHA
    assert a.in_family and a.regression and a.threshold == ALPHA
    assert not b.in_family and not c.in_family and not c.regression and c.threshold is None
    out = format_checks(checks)
    assert "2 left out as unable to detect a collapse" in out and "Holm over the other m = 1" in out
    assert "[no power  ] C | t | id" in out
    assert "the reference cannot detect a collapse of B" in out and "of C" in out


def test_holm_steps_down():
    rejected, thr = holm([0.04, 0.01, 0.02], 0.05)
    assert thr == [0.05, 0.05 / 3, 0.025] and rejected == [True, True, True]
    assert holm([0.04, 0.01, 0.03], 0.05)[0] == [False, True, False]  # 0.03 > 0.025 stops the walk
    assert holm([0.04, 0.02, 0.03], 0.05)[0] == [False, False, False]


def test_metric_regression_beyond_tolerance_fails_within_passes(tmp_path):
    def run(name, err):
        return make_cells(tmp_path / name, [("P", "t", 0, 4, {"action_error": err, "action_error_hold": 0.20})])

    tol = check.METRIC_CHECKS["action_error"].tolerance
    ref = run("ref", 0.05)
    ok = compare_runs(ref, run("ok", 0.05 + 0.5 * tol))
    bad = compare_runs(ref, run("bad", 0.05 + 2 * tol))
    (m_ok,) = [c for c in ok if c.key[-1] == "action_error"]
    (m_bad,) = [c for c in bad if c.key[-1] == "action_error"]
    assert not m_ok.regression and m_bad.regression and "worse by" in m_bad.why
    assert m_ok.detects_collapse and m_ok.detectable.startswith(f"detects a worsening > {tol:g}")
    assert not any(c.key[-1] == "action_error_hold" for c in ok)  # the floor itself is not checked
    assert not any(c.regression for c in ok)
    out = format_checks(ok)
    assert "metrics: 1 check(s)" in out and "WARNING" not in out  # a metric guards a method with no success


def test_a_metric_no_better_than_blind_cannot_detect_a_collapse(tmp_path):
    """The closest floor decides: far from holding still but no better than the mean demo, a broken
    decoder that plays a constant would pass, so the check must say it cannot detect a collapse."""
    tol = check.METRIC_CHECKS["action_error"].tolerance
    floors = {"action_error_hold": 0.20}
    cells = [("Blindish", "t", 0, 4, {"action_error": 0.10, **floors, "action_error_blind": 0.09}),
             ("Sighted", "t", 0, 4, {"action_error": 0.05, **floors, "action_error_blind": 0.05 + 2 * tol})]
    ref = make_cells(tmp_path / "ref", cells)
    checks = {c.key[2]: c for c in compare_runs(ref, make_cells(tmp_path / "new", cells))
              if c.key[-1] == "action_error"}
    assert not checks["Blindish"].detects_collapse
    assert "the mean demo played blind scores 0.09, no worse than the reference's 0.1" in checks["Blindish"].detectable
    assert checks["Sighted"].detects_collapse and "the closest floor, the mean demo played blind" in checks["Sighted"].detectable
    out = format_checks(list(checks.values()))
    assert "the reference cannot detect a collapse of Blindish" in out and "of Sighted" not in out


def test_metric_direction_follows_the_table(tmp_path, monkeypatch):
    monkeypatch.setitem(check.METRIC_CHECKS, "score", check.MetricSpec(higher_is_better=True, tolerance=1.0))
    ref = make_cells(tmp_path / "ref", [("P", "t", 2, 2, {"score": 10.0})])
    better = make_cells(tmp_path / "better", [("P", "t", 2, 2, {"score": 14.0})])
    worse = make_cells(tmp_path / "worse", [("P", "t", 2, 2, {"score": 8.5})])
    assert not regressions(ref, better)
    assert [c.key[-1] for c in regressions(ref, worse)] == ["score"]


def test_metric_no_run_logs_is_not_checked(tmp_path):
    assert not set(check.METRIC_CHECKS) & {"fvd", "delta1", "delta2", "delta3"}
    ref = make_cells(tmp_path / "ref", [("P", "t", 2, 2, {"delta1": 0.9})])
    checks = compare_runs(ref, make_cells(tmp_path / "new", [("P", "t", 2, 2, {"delta1": 0.1})]))
    assert not any(c.regression for c in checks)
    assert "not checked (no tolerance in METRIC_CHECKS): delta1" in format_checks(checks)


def test_warns_for_a_floor_method_and_a_metric_whose_floor_is_too_close(tmp_path, capsys):
    tol = check.METRIC_CHECKS["action_error"].tolerance
    cells = [("Expert", "a", 5, 5, None), ("Expert", "b", 5, 5, None), ("Random", "a", 0, 5, None),
             ("Random", "b", 0, 5, None),
             ("Stuck", "a", 0, 5, {"action_error": 0.10, "action_error_hold": 0.10 + 0.5 * tol})]
    ref = make_cells(tmp_path / "ref", cells)
    new = make_cells(tmp_path / "new", cells)
    checks = compare_runs(ref, new)
    (stuck,) = [c for c in checks if c.key[-1] == "action_error"]
    assert not stuck.detects_collapse and stuck.detectable.startswith("cannot detect a collapse (holding still")
    out = format_checks(checks)
    warning = out[out.index("WARNING"):]
    assert "Random: the reference has no success and no metric to fall from (a floor)" in warning
    assert "the reference cannot detect a collapse of Stuck: cannot detect a collapse (holding still" in warning
    assert "Expert" not in warning
    # warnings alone do not fail the check
    refdir = tmp_path / "refs"
    update_reference(ref, refdir)
    assert main(["check", str(new), "--against", str(refdir)]) == 0
    assert "WARNING" in capsys.readouterr().out


def _floored_by(floor: str) -> list[str]:
    """The checked metrics whose floors include `floor` (action_error: action_error_hold; psnr: psnr_blank)."""
    return [m for m, spec in check.METRIC_CHECKS.items() if floor in dict(spec.floors)]


def _collapsed_copy(ref: Path, dest: Path, metrics_to_floor: str | None = None) -> tuple[Path, int]:
    """A copy of a reference with every success false; with `metrics_to_floor`, each checked metric set
    to that floor's value (what the broken policy the floor stands for scores)."""
    shutil.copytree(ref, dest)
    ep = dest / "episodes.jsonl"
    recs = [json.loads(x) for x in ep.read_text().splitlines() if x.strip()]
    wins = sum(bool(r.get("success")) for r in recs)
    for r in recs:
        r["success"] = False
        if metrics_to_floor:
            for name in _floored_by(metrics_to_floor):
                if name in r.get("metrics", {}) and metrics_to_floor in r["metrics"]:
                    r["metrics"][name] = r["metrics"][metrics_to_floor]
    ep.write_text("".join(json.dumps(r) + "\n" for r in recs))
    return dest, wins


@pytest.mark.parametrize("suite", ["smoke", "sim15-experts", "embodiment-experts", "ablation"])
def test_committed_ci_reference_detects_a_total_collapse(tmp_path, suite):
    ref = CI_REFS / suite
    new, wins = _collapsed_copy(ref, tmp_path / suite)
    if wins == 0:
        pytest.skip(f"results/reference/ci/{suite} has no success at all: nothing to collapse from "
                    "(being regenerated with a metric to guard it)")
    checks = compare_runs(ref, new)
    assert any(c.regression for c in checks)
    # and each method entry with successes in the reference fails, by itself or with its method's other
    # entries (an ablation's rows that succeed once or twice at ci size: the pooled test over them)
    entries = {c.method_entry for c in checks if c.key[-1] == "success_rate" and c.ref > 0 and not c.whole_method}
    failed = {c.method_entry for c in checks if c.regression and not c.whole_method}
    failed |= {e for e in entries for c in checks if c.whole_method and c.regression and c.key[0] == e[0]}
    assert entries <= failed


@pytest.mark.parametrize("floor", sorted(check.FLOORS))
@pytest.mark.parametrize("suite", ["ablation", "gen4d"])
def test_committed_ci_reference_detects_a_collapse_to_a_floor(tmp_path, suite, floor):
    """A method that collapsed to what a floor stands for (holding its pose; playing the mean demo
    blind) scores that floor: every metric check that claims to detect a collapse must then fail."""
    ref = CI_REFS / suite
    recs = [json.loads(x) for x in (ref / "episodes.jsonl").read_text().splitlines() if x.strip()]
    logged = {k for r in recs for k in r.get("metrics") or {}}
    if not logged & set(check.METRIC_CHECKS) or floor not in logged:
        pytest.skip(f"results/reference/ci/{suite} logs no metric of METRIC_CHECKS with floor {floor}")
    new, _ = _collapsed_copy(ref, tmp_path / suite, metrics_to_floor=floor)
    checks = compare_runs(ref, new)
    claims = [c for c in checks if c.key[-1] in _floored_by(floor) and c.detects_collapse]
    assert claims and all(c.regression for c in claims)


def test_a_cell_missing_from_the_run_is_a_regression(tmp_path):
    """A method (or task) that vanished from a run must not pass because nothing was compared."""
    ref = make_run(tmp_path / "ref", 5, n=5, label="Expert")
    manifest = json.loads((ref / "manifest.json").read_text())
    with RunStore.open(ref, manifest, {}) as s:  # a second method entry in the reference only
        s.append({"unit_id": "R-0", "method": "m", "label": "Random", "variant": None, "task": "t",
                  "regime": "id", "seed": 100000, "success": False, "steps": 10})
    new = make_run(tmp_path / "new", 5, n=5, label="Expert")
    checks = compare_runs(ref, new)
    missing = [c for c in checks if c.why == "missing from the run"]
    assert len(missing) == 1 and missing[0].regression and missing[0].key[2] == "Random"
    assert "no episodes" in format_checks(checks)


def test_the_entries_of_one_method_pooled_detect_their_collapse_together(tmp_path):
    """An ablation at ci size: seven variants of one method, each 1 success in 10 (no test of its own can
    fall far enough); all of them together, 7 of 70 -> 0 of 70, can."""
    def write(root, successes):
        manifest = {"suite": "synthetic", "suite_version": 1, "suite_sha256": "x", "profile": "ci", "run_id": root.name}
        with RunStore.open(root, manifest, {}) as s:
            for v in range(7):
                for i in range(10):
                    s.append({"unit_id": f"{v}-{i}", "method": "m", "label": f"V{v}", "variant": f"v{v}", "task": "t",
                              "regime": "id", "seed": 100000 + i, "success": i < successes, "steps": 10})
        return root

    ref, new = write(tmp_path / "ref", 1), write(tmp_path / "new", 0)
    checks = compare_runs(ref, new)
    whole = [c for c in checks if c.whole_method]
    assert len(whole) == 1 and whole[0].pooled_entries == 7 and whole[0].regression
    assert not any(c.regression for c in checks if not c.whole_method)
    out = format_checks(checks)
    assert "[all 7 entries, pooled over 7 cells]" in out and "a collapse of all its 7 entries together" in out
