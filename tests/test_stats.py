import pytest

from harness.stats import wilson_interval


def test_wilson_known_values():
    # Reference values of the Wilson score interval (z = 1.96).
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = wilson_interval(0, 3)
    assert lo == 0.0 and hi == pytest.approx(0.5615, abs=1e-4)
    lo, hi = wilson_interval(100, 100)
    assert hi == 1.0 and lo == pytest.approx(0.9630, abs=1e-4)


def test_wilson_no_trials():
    assert wilson_interval(0, 0) == (0.0, 1.0)
