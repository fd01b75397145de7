"""Results files: bad rows name the file and the row."""

import json

import pytest

from harness.core.errors import StoreError
from harness.results import read_cells_file

GOOD = {"source": "paper", "method": "m", "variant": None, "task": "t", "regime": "id",
        "metric": "success_rate", "value": 0.5, "n": 10, "successes": 5, "aggregate": False}


def write(tmp_path, rows):
    p = tmp_path / "cells.jsonl"
    p.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return p


def test_good_file_reads(tmp_path):
    assert len(read_cells_file(write(tmp_path, [GOOD]))) == 1


@pytest.mark.parametrize("bad,needle", [
    ({k: v for k, v in GOOD.items() if k != "metric"}, "row 2 has no 'metric' column"),
    ({**GOOD, "task": "u", "value": "high"}, "row 2: 'value' of metric 'success_rate' should be a finite number"),
    ({**GOOD, "task": "u", "n": -3}, "row 2: 'n' should be a non-negative integer"),
    ({**GOOD, "task": "u", "value": 47.7}, "outside [0, 1]"),
    ({**GOOD, "task": "u", "aggregate": "no"}, "row 2: 'aggregate' should be bool"),
    (dict(GOOD), "row 2 repeats the cell"),
])
def test_bad_rows_name_file_and_row(tmp_path, bad, needle):
    p = write(tmp_path, [GOOD, bad])
    with pytest.raises(StoreError) as e:
        read_cells_file(p)
    assert str(p) in str(e.value) and needle in str(e.value)
