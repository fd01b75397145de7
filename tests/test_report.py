"""`harness report RUN` (harness/report.py): a self-contained HTML page per run folder, checked in a headless
Chromium over the DevTools protocol (tests/browser.py): every table, image and inline SVG rendered with a
size, no console error, no script, nothing fetched from anywhere. Run files are untrusted: their text is
escaped. The checker itself is shown to fail on a broken page."""

import html
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from browser import Browser, find_chromium
from harness.cli import main
from harness.core.errors import HarnessError
from harness.recording import EpisodeRecording, recording_path, write_recording
from harness.report import build_report, default_out, write_report

ROOT = Path(__file__).resolve().parent.parent
REF = ROOT / "results" / "reference" / "ci"
EVIL = '<script>alert("x")</script>"><img src=x onerror=alert(1)>'


@pytest.fixture(scope="module")
def browser():
    if find_chromium() is None:
        pytest.skip("no chromium binary (Debian: apt-get install chromium); the page checks need a headless browser")
    with Browser() as b:
        yield b


def _copy_run(src: Path, dest: Path) -> Path:
    dest.mkdir(parents=True)
    for name in ("manifest.json", "episodes.jsonl"):
        shutil.copy(src / name, dest / name)
    return dest


def _counts(text: str) -> dict:
    """What the HTML source holds: the browser must have rendered each of these."""
    body = re.sub(r"<svg\b.*?</svg>", "<svg></svg>", text, flags=re.S)  # outer SVGs only
    return {"tables": len(re.findall(r"<table\b", text)), "images": len(re.findall(r"<img\b", body)),
            "svgs": len(re.findall(r"<svg\b", body))}


def _assert_rendered(page, text: str) -> None:
    assert page.ok, page.problems
    want = _counts(text)
    got = {"tables": len(page.tables), "images": len(page.images), "svgs": len(page.svgs)}
    assert got == want, (got, want)
    assert page.scripts == 0 and not page.external and not page.resources


def _records(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines() if line.strip()]


# --- committed runs ------------------------------------------------------------------------------------------


def test_a_committed_policy_run_renders_every_table_and_chart(tmp_path, browser):
    run = REF / "simulation"
    out = tmp_path / "sim.html"
    assert main(["report", str(run), "--out", str(out)]) == 0
    text = out.read_text()
    page = browser.check(out)
    _assert_rendered(page, text)
    assert "simulation-ci" in page.title
    tasks = {r["task"] for r in _records(run)}
    charts = [s for s in page.svgs if s["label"].endswith(": success rate")]
    assert len(charts) == len(tasks)  # one success chart per task, a cluster per regime
    assert len(page.tables) >= 4  # summary, per cell, a paper table, provenance...
    assert "Wilson 95" in text and "action_error" in text  # the intervals; the other logged metrics
    assert "has no recordings" in text and "--record" in text  # and how to make them
    for needle in ("git commit", "Packages", "test seeds", "harness run --suite simulation"):
        assert needle in text, needle


def test_a_world_model_run_shows_its_4d_metrics(tmp_path, browser):
    out = write_report(ROOT / "results" / "gen4d-small", tmp_path / "g.html")
    text = out.read_text()
    page = browser.check(out)
    _assert_rendered(page, text)
    labels = [s["label"] for s in page.svgs]
    for metric in ("psnr", "ssim", "absrel", "delta1", "chamfer_l1"):
        assert any(lab.startswith(metric + " (") for lab in labels), (metric, labels)
    assert 'id="success"' not in text  # a world-model run has no success to chart
    assert "blank rollout" in text


# --- recordings ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """The ci gen4d reference run with recordings made through harness/recording.py: two world-model episodes
    (predicted and recorded frames), one with an action chunk and an executed path, one recording of no
    logged unit, and one file that is not a recording."""
    run = _copy_run(REF / "gen4d", tmp_path_factory.mktemp("rec") / "gen4d-run")
    recs = _records(run)
    rng = np.random.default_rng(0)
    T, H, W = 6, 24, 32
    for i, r in enumerate(recs[:3]):
        extra = {}
        if i == 2:
            extra = dict(chunk=rng.normal(size=(T, 7)).astype(np.float32),
                         predicted_ee=rng.normal(size=(T, 3)), executed_ee=np.cumsum(rng.normal(size=(20, 3)), 0))
        write_recording(recording_path(run, r["unit_id"]), EpisodeRecording(
            r["unit_id"], label=r["label"], task=r["task"], seed=r["seed"],
            first_rgb=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
            predicted_rgb=rng.integers(0, 256, (T, H, W, 3), dtype=np.uint8),
            truth_rgb=rng.integers(0, 256, (T, H, W, 3), dtype=np.uint8), **extra))
    write_recording(recording_path(run, "orphan0000"), EpisodeRecording(
        "orphan0000", label=EVIL, first_rgb=np.zeros((H, W, 3), np.uint8), executed_ee=np.eye(3)))
    recording_path(run, "zzbroken").write_bytes(b"not a rerun file")
    return run, recs[:3]


def test_a_run_with_recordings_shows_a_strip_of_predicted_and_recorded_frames(recorded_run, tmp_path, browser):
    run, recs = recorded_run
    out = write_report(run, tmp_path / "r.html", episodes=10)
    text = out.read_text()
    page = browser.check(out)
    _assert_rendered(page, text)
    assert len(re.findall(r'<div class="episode">', text)) == 5  # every recording, the broken one as a message
    frames = [i for i in page.images if " frame " in i["alt"]]
    assert len(frames) == 3 * 2 * 6  # three episodes, predicted + recorded, six steps each
    assert all(i["natural"] == [32, 24] and i["src"].startswith("data:image/png;base64,") for i in page.images)
    assert sum(1 for i in page.images if i["alt"].endswith("first observed frame")) == 4
    assert sum(1 for s in page.svgs if s["label"].endswith("end-effector paths")) == 2
    assert "zzbroken.rrd: not a rerun recording" in text
    assert "not in episodes.jsonl" in text  # the orphan
    for r in recs:
        assert r["unit_id"] in text

    few = write_report(run, tmp_path / "few.html", episodes=2).read_text()
    assert len(re.findall(r'<div class="episode">', few)) == 2
    assert "2 of the run's 5 recorded episodes" in few
    # the first recorded episodes of the methods first in the suite's order, one method after another
    order = [m["label"] for m in json.loads((run / "manifest.json").read_text())["methods"]]
    want = sorted({r["label"] for r in recs}, key=order.index)[:2]
    shown = re.findall(r'<div class="episode"><h3>([^<]*?) · ', few)
    assert shown == [html.escape(x) for x in want], (shown, want)


# --- the checker can fail -----------------------------------------------------------------------------------


def test_the_checker_catches_a_broken_image_an_empty_table_and_script_errors(tmp_path, browser):
    from harness.report_charts import png_data_uri

    good = png_data_uri(np.full((4, 5, 3), 200, np.uint8))
    page = tmp_path / "bad.html"
    page.write_text(f"""<!DOCTYPE html><html><head><title>bad</title></head><body>
        <img src="{good}" alt="good"><img src="data:image/png;base64,iVBORw0KGgoAAAAN" alt="broken">
        <table></table><table><tr><td>ok</td></tr></table>
        <svg width="20" height="20"><rect width="5" height="5"/></svg>
        <script>console.error("boom"); setTimeout(() => {{ throw new Error("late failure"); }}, 0);</script>
        </body></html>""")
    res = browser.check(page)
    assert not res.ok
    assert [i["alt"] for i in res.broken_images] == ["broken"]
    assert len(res.empty_tables) == 1 and len(res.tables) == 2
    assert not res.empty_svgs
    errors = " | ".join(res.errors)
    assert "boom" in errors and "late failure" in errors, res.errors

    fine = tmp_path / "fine.html"
    fine.write_text(f'<!DOCTYPE html><html><body><img src="{good}" alt="good"></body></html>')
    ok = browser.check(fine)
    assert ok.ok, ok.problems
    assert ok.images[0]["natural"] == [5, 4]


# --- untrusted text -----------------------------------------------------------------------------------------


def test_text_from_the_run_is_escaped(tmp_path, browser):
    run = _copy_run(REF / "smoke", tmp_path / "evil-run")
    recs = _records(run)
    for r in recs:
        if r["method"] == "random":
            r["label"] = EVIL
            r["failure"] = EVIL if r.get("failure") else r.get("failure")
    (run / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    man = json.loads((run / "manifest.json").read_text())
    man["run_id"] = EVIL
    man["command"] = ["harness", "run", EVIL]
    man["suite_text"] = EVIL
    man["methods"][0]["label"] = EVIL
    man["provenance"]["packages"][EVIL] = EVIL
    (run / "manifest.json").write_text(json.dumps(man))
    text = build_report(run)
    assert "<script" not in text.lower() and "<img src=x" not in text and "onerror=alert" not in text.replace(
        "onerror=alert(1)&gt;", "")
    assert "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt;" in text
    out = write_report(run, tmp_path / "evil.html")
    page = browser.check(out)
    _assert_rendered(page, out.read_text())
    assert page.title.startswith('Run report: <script>alert("x")')  # shown as text, not run


# --- bad input ----------------------------------------------------------------------------------------------


def test_a_bad_run_folder_is_refused_naming_the_folder_and_the_fix(tmp_path, capsys):
    with pytest.raises(HarnessError, match=r"nowhere: no such run folder; give a folder `harness run` wrote"):
        write_report(tmp_path / "nowhere")
    half = tmp_path / "half"
    half.mkdir()
    (half / "manifest.json").write_text("{}")
    with pytest.raises(HarnessError, match=r"half: not a run folder, it has no episodes.jsonl"):
        write_report(half)
    with pytest.raises(HarnessError, match=r"published cells, not episodes: .*harness tables"):
        write_report(ROOT / "results" / "paper", tmp_path / "p.html")
    torn = _copy_run(REF / "smoke", tmp_path / "torn")
    with open(torn / "episodes.jsonl", "a") as fh:
        fh.write("{not json\n")
    with pytest.raises(HarnessError, match=r"episodes.jsonl: line 21 is not valid JSON"):
        write_report(torn)
    assert main(["report", "no-such-run", "--results-dir", str(tmp_path)]) == 2
    assert "no run folder 'no-such-run'" in capsys.readouterr().err
    with pytest.raises(HarnessError, match="--episodes -1"):
        write_report(torn, episodes=-1)


def test_the_default_page_is_in_the_run_folder(tmp_path):
    run = _copy_run(REF / "smoke", tmp_path / "results" / "smoke-ci-x")
    assert main(["report", "smoke-ci-x", "--results-dir", str(tmp_path / "results"), "--episodes", "0"]) == 0
    assert default_out(run) == run / "report" / "index.html" and default_out(run).is_file()
    folder = tmp_path / "pages"
    folder.mkdir()
    assert write_report(run, folder) == folder / "index.html"
