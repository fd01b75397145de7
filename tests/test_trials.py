"""Operator trial CSVs -> run folder -> cells -> the real-world table; and every malformed CSV refused
with the file, line and column named."""

import json

import pytest

from harness.core.errors import ConfigError, StoreError
from harness.results import load_source
from harness.store import EPISODES, read_jsonl
from harness.tables.base import Rendered
from harness.tables.realworld import RealWorldTable
from harness.trials import ingest_command, ingest_trials, read_trials, unit_id

HEADER = "arm,task,method,trial,success,operator,notes,duration_s\n"
# Methods outside the catalog (a lab's own names): the table then imports no method plugin (torch).
# xarm7/Lift: act 3/4, pi0 1/4; xarm7/Stack: act 2/2, pi0 0/2;
# yam/Lift: act 1/2, pi0 2/2; yam/Stack: act 0/2 (pi0 has no trials there).
ROWS = """\
xarm7,Lift,act,0,1,ana,,31.5
xarm7,Lift,act,1,yes,ana,,
xarm7,Lift,act,2,FAIL,ana,"gripper slipped, retried",
xarm7,Lift,act,3,success,ana,,
xarm7,Lift,pi0,0,0,bo,,
xarm7,Lift,pi0,1,false,bo,,
xarm7,Lift,pi0,2,True,bo,,
xarm7,Lift,pi0,3,no,bo,,
xarm7,Stack,act,0,1,ana,,
xarm7,Stack,act,1,1,ana,,
xarm7,Stack,pi0,0,0,bo,,
xarm7,Stack,pi0,1,0,bo,,
yam,Lift,act,0,1,cy,,
yam,Lift,act,1,0,cy,,
yam,Lift,pi0,0,1,cy,,
yam,Lift,pi0,1,1,cy,,
yam,Stack,act,0,0,cy,,
yam,Stack,act,1,0,cy,,
"""
MORE = "yam,Stack,pi0,0,1,cy,,\nyam,Stack,pi0,1,0,cy,,\n"


@pytest.fixture(autouse=True)
def quick_provenance(monkeypatch):
    """provenance.collect() imports torch (about 1.5 s); these tests check where it goes, not what it holds."""
    monkeypatch.setattr("harness.trials.provenance.collect", lambda: {"python": "test"})


def write(tmp_path, text, name="trials.csv", bom=False):
    p = tmp_path / name
    p.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return p


def rates(out):
    cells = load_source(str(out)).cells
    sr = cells[cells["metric"] == "success_rate"]
    return {(r.task, r.method): (r.successes, r.n) for r in sr.itertuples()}


def test_ingest_gives_cells_and_the_realworld_table(tmp_path):
    csv_path = write(tmp_path, HEADER + ROWS, bom=True)  # a BOM, as spreadsheets write it
    out = tmp_path / "run"
    s = ingest_trials(csv_path, out)
    assert (s.added, s.already_logged, s.total) == (18, 0, 18)
    assert rates(out) == {
        ("real-xarm7/Lift", "act"): (3, 4), ("real-xarm7/Lift", "pi0"): (1, 4),
        ("real-xarm7/Stack", "act"): (2, 2), ("real-xarm7/Stack", "pi0"): (0, 2),
        ("real-yam/Lift", "act"): (1, 2), ("real-yam/Lift", "pi0"): (2, 2),
        ("real-yam/Stack", "act"): (0, 2)}
    man = json.loads((out / "manifest.json").read_text())
    assert (man["suite"], man["profile"], man["capability"], man["source"]) == \
        ("real-replay", "real", "policy", "operator trials")
    assert man["trials_csv"]["sha256"] == man["suite_sha256"] and man["provenance"] == {"python": "test"}
    rec = read_jsonl(out / EPISODES)[2]
    assert rec["success"] is False and rec["failure"] == "trial failed" and rec["robot"] == "xarm7"
    assert rec["trial"] == {"operator": "ana", "notes": "gripper slipped, retried"}  # no date column
    assert read_jsonl(out / EPISODES)[0]["wall_s"] == 31.5 and len(rec["unit_id"]) == 24

    built = RealWorldTable().build(load_source(str(out)))
    assert isinstance(built, Rendered)
    assert "(a) xArm7" in built.markdown and "(b) YAM" in built.markdown and "xArm7" in built.latex
    v = built.values
    assert v[("xArm7", "act", "Lift")] == (75.0, True)
    assert v[("xArm7", "pi0", "Lift")] == (25.0, False)
    assert v[("xArm7", "act", "Avg.")][0] == 87.5
    assert v[("YAM", "pi0", "Lift")] == (100, True)  # YAM: integers, no average (the paper's style)
    assert v[("YAM", "act", "Stack")][0] == 0 and ("YAM", "pi0", "Avg.") not in v
    assert v[("YAM", "pi0", "Stack")] == (None, False)  # no trials: shown as "-"


def test_reingest_adds_nothing_and_more_rows_add_only_those(tmp_path, capsys):
    out = tmp_path / "run"
    first = write(tmp_path, HEADER + ROWS)
    ingest_trials(first, out)
    before = (out / EPISODES).read_text()
    again = ingest_trials(first, out)
    assert (again.added, again.already_logged) == (0, 18)
    assert (out / EPISODES).read_text() == before

    grown = write(tmp_path, HEADER + ROWS + MORE, name="trials-v2.csv")
    assert ingest_command(grown, out) == 0
    said = capsys.readouterr().out
    assert "20 trial(s)" in said and "2 new" in said and f"harness tables --source {out}" in said
    text = (out / EPISODES).read_text()
    assert text.startswith(before) and len(read_jsonl(out / EPISODES)) == 20
    assert rates(out)[("real-yam/Stack", "pi0")] == (1, 2)
    assert len(read_jsonl(out / "manifests.jsonl")) == 1  # the first CSV's manifest, kept


def test_changed_or_dropped_trial_is_refused_and_the_folder_kept(tmp_path):
    out = tmp_path / "run"
    ingest_trials(write(tmp_path, HEADER + ROWS), out)
    manifest, log = (out / "manifest.json").read_text(), (out / EPISODES).read_text()
    changed = write(tmp_path, HEADER + ROWS.replace("xarm7,Lift,pi0,2,True", "xarm7,Lift,pi0,2,0") + MORE,
                    name="changed.csv")
    with pytest.raises(StoreError) as e:
        ingest_trials(changed, out)
    msg = str(e.value)
    assert "changed.csv: line 8, column 'success'" in msg and "trial 2 of xarm7/Lift pi0" in msg
    assert "success=True" in msg and "success=False" in msg and "append-only" in msg
    dropped = write(tmp_path, HEADER + ROWS.replace("yam,Stack,act,1,0,cy,,\n", ""), name="dropped.csv")
    with pytest.raises(StoreError, match="trial 1 of real-yam/Stack act .* no row of .*dropped.csv"):
        ingest_trials(dropped, out)
    assert (out / "manifest.json").read_text() == manifest and (out / EPISODES).read_text() == log
    with pytest.raises(StoreError, match="suite_version: folder has 1, this ingest writes 2"):
        ingest_trials(write(tmp_path, HEADER + ROWS), out, suite_version=2)


def test_label_defaults_to_method_and_is_part_of_the_key(tmp_path):
    p = write(tmp_path, " Arm,Task,Method,Label,Trial,Success\r\n"  # a spreadsheet's header: any case, CRLF
                        "yam,Lift,pi0,,0,1\nyam,Lift,pi0,pi0 (our finetune),0,0\n")
    a, b = read_trials(p)
    assert a["label"] == "pi0" and b["label"] == "pi0 (our finetune)" and unit_id(a) != unit_id(b)


@pytest.mark.parametrize("text, expect", [
    ("arm,task,method,success\nxarm7,Lift,pi0,1\n",
     ["line 1 (header)", "missing required column(s) trial", "Columns found: 'arm', 'task', 'method', 'success'"]),
    ("arm,task,method,trial,sucess\nxarm7,Lift,pi0,0,1\n",
     ["line 1 (header)", "column E: unknown column 'sucess' (did you mean 'success'?)"]),
    (HEADER + "xarm7,Lift,pi0,0,maybe,,,\n",
     ["line 2, column 'success' (E)", "success must be one of 1/0/true/false/yes/no/success/fail", "got 'maybe'"]),
    (HEADER + "xarm7,Lift,pi0,0,1,,,\nxarm7,Lift,pi0,1.5,1,,,\n",
     ["line 3, column 'trial' (D)", "whole number", "got '1.5'"]),
    (HEADER + "xarm7,Lift,pi0,-1,1,,,\n", ["line 2, column 'trial' (D)", "got '-1'"]),
    (HEADER + "xarm7,Lift,pi0,0,1,,,\nxarm7,Lift,pi0,1,1,,,\nxarm7,Lift,pi0,0,0,,,\n",
     ["line 4, column 'trial'", "trial 0 of xarm7/Lift pi0 is already on line 2"]),
    ("", ["the file is empty", "arm,task,method,trial,success"]),
    ("\n \n,,\n", ["the file is empty"]),
    (HEADER, ["line 1 is a header but no trial follows it"]),
    (HEADER + "\n\n,,,,,,,\n", ["no trial follows"]),
    (HEADER + "xarm7,,pi0,0,1,,,\n", ["line 2, column 'task' (B): empty"]),
    (HEADER + "XArm7,Lift,PointAction,0,1,,,\n",
     ["2 problems", "line 2, column 'arm' (A)", "got 'XArm7'", "column 'method' (C)", "'pointaction'"]),
    (HEADER + "real-xarm7,robosuite/Lift,pi0,0,1,,,\n", ["without 'real-'", "must not contain '/'"]),
    (HEADER + "xarm7,Lift,pi0,0,1,,,,\n", ["line 2: 9 cells, the header has 8"]),
    (HEADER + "xarm7,Lift,pi0,0,1,,,fast\n", ["column 'duration_s' (H)", "got 'fast'"]),
    (HEADER + 'xarm7,Lift,pi0,0,1,,"open\n', ["line 2", "not valid CSV"]),
    ("arm,task,method,trial,success,success\nxarm7,Lift,pi0,0,1,1\n", ["'success' is also column E"]),
])
def test_malformed_csv_names_file_line_and_column(tmp_path, text, expect):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        read_trials(p)
    msg = str(e.value)
    assert str(p) in msg
    for part in expect:
        assert part in msg, (part, msg)


def test_line_numbers_count_quoted_line_breaks_and_blank_lines(tmp_path):
    p = write(tmp_path, HEADER + 'xarm7,Lift,pi0,0,1,ana,"two\nlines",\n\nxarm7,Lift,pi0,1,nope,ana,,\n')
    with pytest.raises(ConfigError, match="line 5, column 'success'"):
        read_trials(p)


def test_a_folder_that_is_not_a_run_folder_is_left_alone(tmp_path):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "readme.txt").write_text("mine")
    with pytest.raises(StoreError, match="not a run folder"):
        ingest_trials(write(tmp_path, HEADER + ROWS), out)
    assert sorted(p.name for p in out.iterdir()) == ["readme.txt"]


def test_not_utf8_and_missing_file(tmp_path):
    p = tmp_path / "latin1.csv"
    p.write_bytes(HEADER.encode() + "xarm7,Lift,pi0,0,1,Jos\xe9,,\n".encode("latin-1"))
    with pytest.raises(ConfigError, match="line 2 is not UTF-8"):
        read_trials(p)
    with pytest.raises(ConfigError, match="does not exist"):
        read_trials(tmp_path / "nope.csv")
