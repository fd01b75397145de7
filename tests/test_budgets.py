"""PointAction's typed budgets: what a size trains is one typed config, and it is part of every unit id."""

import dataclasses
import json
from pathlib import Path

import pytest

from harness.runner import RunOptions, plan
from methods.pointaction import budgets

ROOT = Path(__file__).resolve().parent.parent


def _logged_ids(run: str) -> set[str]:
    lines = (ROOT / "results" / run / "episodes.jsonl").read_text().splitlines()
    return {json.loads(line)["unit_id"] for line in lines if line.strip()}


def test_a_changed_budget_makes_other_units_even_without_a_version_bump(monkeypatch, tmp_path):
    small = plan(RunOptions(suite="ablation", profile="small", results_dir=tmp_path))
    assert {u.unit_id for u in small.units} == _logged_ids("ablation-small")  # the committed run resumes
    assert all(not u.identity for u in small.units)  # its budget is the one its results were logged with
    more = dataclasses.replace(budgets.BUDGETS["small"], decoder_steps=2401)
    monkeypatch.setitem(budgets.BUDGETS, "small", more)
    changed = plan(RunOptions(suite="ablation", profile="small", results_dir=tmp_path))
    assert not {u.unit_id for u in changed.units} & _logged_ids("ablation-small")
    assert {u.identity["budget"] for u in changed.units} == {more.fingerprint()}
    assert not {t.train_id for t in changed.trainings} & {t.train_id for t in small.trainings}


def test_every_size_is_a_complete_typed_budget():
    for size, b in budgets.BUDGETS.items():
        assert b.decoder.model == b.world.model == b.segmenter.model == b.depth.model == size
        assert b.decoder_steps > 0 and b.decoder_batch > 0 and b.segmenter_steps > 0 and b.depth_steps > 0
        json.dumps(b.as_dict())  # plain values: what ids and part keys hash
    with pytest.raises(ValueError, match="precision 'half'"):
        dataclasses.replace(budgets.BUDGETS["tiny"], precision="half").for_this_machine()
