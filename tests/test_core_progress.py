"""Issue 35: long loops show a bar with an ETA on a terminal and plain lines elsewhere (harness/core/progress.py)."""

import io

import pytest

from harness.core.progress import Meter, clock, mode


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_off_a_terminal_with_rate_and_eta(monkeypatch):
    monkeypatch.delenv("HARNESS_PROGRESS", raising=False)
    out = io.StringIO()
    m = Meter(4, "train decoder", unit="steps", stream=out, min_interval=0)
    m.t0 -= 8  # eight seconds in
    m.advance(note="loss 0.5")
    m.advance()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and "\r" not in out.getvalue() and "#" not in out.getvalue()
    assert "[train decoder] 2/4 steps (50%)" in lines[-1] and "ETA 00:00:0" in lines[-1] and "loss 0.5" in lines[-1]
    m.advance(2)
    assert "4/4 steps (100%)" in out.getvalue().splitlines()[-1] and "ETA 00:00:00" in out.getvalue()


def test_plain_lines_are_rate_limited(monkeypatch):
    out = io.StringIO()
    m = Meter(1000, "demos x", stream=out, min_interval=3600)
    for _ in range(999):
        m.advance()
    assert len(out.getvalue().splitlines()) == 1  # the first, then nothing for an hour ...
    m.advance()
    assert len(out.getvalue().splitlines()) == 2  # ... but always the last


def test_a_bar_redraws_one_line_on_a_terminal(monkeypatch):
    monkeypatch.delenv("HARNESS_PROGRESS", raising=False)
    out = _Tty()
    with Meter(10, "run", stream=out) as m:
        assert m.mode == "bar"
        m.advance(5)
    text = out.getvalue()
    assert text.count("\n") == 1 and "\r" in text and "#" * 12 in text and "5/10" in text


@pytest.mark.parametrize("value, tty, expected", [("plain", True, "plain"), ("off", True, "off"), ("bar", False, "bar"),
                                                  ("auto", False, "plain"), ("nonsense", True, "bar")])
def test_harness_progress_overrides_the_guess(monkeypatch, value, tty, expected):
    monkeypatch.setenv("HARNESS_PROGRESS", value)
    assert mode(_Tty() if tty else io.StringIO()) == expected


def test_off_writes_nothing_and_a_closed_stream_never_fails_the_loop(monkeypatch):
    monkeypatch.setenv("HARNESS_PROGRESS", "off")
    out = io.StringIO()
    Meter(3, "x", stream=out, min_interval=0).advance(3)
    assert out.getvalue() == ""
    monkeypatch.setenv("HARNESS_PROGRESS", "plain")
    closed = io.StringIO()
    closed.close()
    m = Meter(3, "x", stream=closed, min_interval=0)
    m.advance(3)  # no ValueError
    assert m.mode == "off"


def test_clock():
    assert clock(3725) == "01:02:05" and clock(float("inf")) == "--:--:--" and clock(90_000) == "25:00:00"
