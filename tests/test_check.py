"""`harness check` on synthetic runs: equal passes, a clear drop fails, a drop within noise passes."""

import json

import pytest

from harness.check import compare_runs, reference_for
from harness.cli import main
from harness.errors import HarnessError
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


def test_metric_tolerance(tmp_path):
    ref = make_run(tmp_path / "ref", 10, metrics={"psnr": 20.0, "absrel": 0.10})
    ok = make_run(tmp_path / "ok", 10, metrics={"psnr": 19.8, "absrel": 0.11})
    bad = make_run(tmp_path / "bad", 10, metrics={"psnr": 18.0, "absrel": 0.20})
    assert not regressions(ref, ok)
    assert {c.key[-1] for c in regressions(ref, bad)} == {"psnr", "absrel"}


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
    from pathlib import Path

    from harness.catalog import SUITES
    from harness.suite import load_suite

    root = Path(__file__).resolve().parent.parent
    man = json.loads((root / "results" / "reference" / "ci" / "smoke" / "manifest.json").read_text())
    spec = load_suite(SUITES.get("smoke"))
    assert (man["suite"], man["suite_version"], man["suite_sha256"], man["profile"]) == \
        ("smoke", spec.version, spec.sha256, "ci")
