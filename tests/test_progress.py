import io

from harness.progress import Progress


def test_progress_line_counts_success_and_eta():
    p = Progress(4, "s/ci", stream=io.StringIO(), min_interval=0)
    p.t0 -= 10  # ten seconds in
    p.update(True)
    p.update(False)
    line = p.line()
    assert "2/4 units" in line and "success 1/2 (50%)" in line and "ETA 00:00:1" in line
    p.update(None)
    assert "1 errors" in p.line()
    out = p.stream.getvalue().splitlines()
    assert len(out) == 3  # not a TTY: one line per update at min_interval=0
