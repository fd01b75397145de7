import io

from harness.progress import Progress


def test_progress_line_counts_success_and_eta():
    p = Progress(4, "s/ci", stream=io.StringIO(), min_interval=0)
    p.t0 -= 10  # ten seconds in
    p.update(True)
    p.update(False)
    line = p.line()
    assert "2/4 units" in line and "success 1/2 (50%)" in line and "ETA 00:00:1" in line
    p.update(None, error=True)
    assert "1 errors" in p.line()
    out = p.stream.getvalue().splitlines()
    assert len(out) == 3  # not a TTY: one line per update at min_interval=0


def test_progress_world_model_units_count_as_done_without_success():
    p = Progress(3, "gen4d/ci", stream=io.StringIO(), min_interval=0)
    p.update(None)  # a world-model unit: scores, no success
    p.update(None)
    assert "2/3 units" in p.line() and "success -" in p.line() and "errors" not in p.line()

