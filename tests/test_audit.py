import pytest

from harness.audit import audit, evaluate, format_verdicts
from harness.core.errors import ConfigError
from harness.results import load_source

# What the paper's prose gets wrong about its own tables (checked by hand against the LaTeX):
EXPECTED_INCONSISTENT = {
    "margin-gr00t-id",  # "+4.1% over GR00T N1.7" (ID): 47.7 - 44.5 = 3.2
    "drop-gr00t",  # "GR00T N1.7 degrades ... (-6.0%)": 37.6 - 44.5 = -6.9
    "ablation-rollouts",  # "evaluated 100 times": 25.1% of 100 is not a whole number of successes
    "sim-rollouts-pi05-ood-task",  # 6.9% of 5 x 100 rollouts = 34.5 successes
    # The appendix's per-task table reports GR00T N1.5 and pi0, the main table GR00T N1.7 and pi0.5:
    "breakdown-gr00t-id", "breakdown-gr00t-env", "breakdown-gr00t-task",
    "breakdown-pi-id", "breakdown-pi-env", "breakdown-pi-task",
}


@pytest.fixture(scope="module")
def verdicts():
    return audit(load_source("paper"))


def test_audit_reports_every_inconsistency(verdicts):
    assert {v.id for v in verdicts if v.consistent is False} == EXPECTED_INCONSISTENT
    assert all(v.consistent is not None for v in verdicts), "every claim must be checkable on the paper set"


def test_audit_shows_computed_beside_claimed(verdicts):
    by_id = {v.id: v for v in verdicts}
    assert by_id["margin-cosmos-id"].computed == pytest.approx(2.5) and by_id["margin-cosmos-id"].consistent
    assert by_id["margin-gr00t-id"].computed == pytest.approx(3.2)
    assert by_id["ood-task-ratio-vla"].computed == [pytest.approx(1.977, abs=1e-3), pytest.approx(2.464, abs=1e-3)]
    text = format_verdicts(verdicts)
    assert "[INCONSISTENT] drop-gr00t: claimed -6.0, computed -6.9" in text
    assert f"{len(verdicts)} claims:" in text


def test_a_changed_table_flips_a_claim(tmp_path):
    import json
    import shutil
    from pathlib import Path

    src = Path(__file__).resolve().parent.parent / "results" / "paper"
    shutil.copytree(src, tmp_path / "paper")
    path = tmp_path / "paper" / "cells.jsonl"
    rows = [json.loads(x) for x in path.read_text().splitlines()]
    for r in rows:  # make the GR00T N1.7 ID aggregate what the prose's margin implies (47.7 - 4.1)
        if r["method"] == "gr00t-n1.7" and r["regime"] == "id":
            r["value"], r["successes"] = 0.436, 436
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    v = {x.id: x for x in audit(load_source("paper", paper_dir=tmp_path / "paper"))}
    assert v["margin-gr00t-id"].consistent is True and v["margin-cosmos-id"].consistent is True


def test_bad_claim_is_a_clear_error():
    with pytest.raises(ConfigError, match="no 'op'"):
        evaluate({"id": "x", "claimed": 1, "text": "t"}, {})
