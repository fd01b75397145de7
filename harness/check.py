"""`harness check RUN --against DIR`: regression check of a run against a committed reference.

Success rates: for each cell present in both (same method, variant, label, task, regime), a
one-sided Fisher exact test of H1 "the new success rate is lower than the reference's" on the
episode counts; the p-values of all cells are Holm-Bonferroni corrected at family alpha = 0.05, so a
suite with many cells does not raise false alarms by multiplicity. 4D metrics: a regression when the
new mean is worse than the reference's by more than the metric's stated tolerance (METRIC_TOLERANCE).
A comparison across suite versions or profiles is refused: the cells would not measure the same thing.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from harness.errors import HarnessError
from harness.results import cells_from_runs
from harness.store import EPISODES, MANIFEST

ALPHA = 0.05
# metric: (higher is better, tolerance in the metric's unit)
METRIC_TOLERANCE = {
    "psnr": (True, 0.5), "ssim": (True, 0.02), "fvd": (False, 25.0), "absrel": (False, 0.02),
    "delta1": (True, 0.02), "delta2": (True, 0.02), "chamfer_l1": (False, 0.02),
}
CELL_KEY = ["method", "variant", "label", "task", "regime", "metric"]


@dataclass(frozen=True)
class CellCheck:
    key: tuple
    ref: float
    new: float
    ref_n: int
    new_n: int
    p_value: float | None  # success cells
    threshold: float | None  # Holm threshold used for this cell
    regression: bool
    why: str


def reference_for(run_dir: Path, against: Path) -> Path:
    man = json.loads((Path(run_dir) / MANIFEST).read_text())
    against = Path(against)
    if (against / MANIFEST).is_file():
        return against
    cand = against / man["suite"]
    if (cand / MANIFEST).is_file():
        return cand
    raise HarnessError(f"no reference for suite {man['suite']!r} in {against} (looked for {cand}/{MANIFEST}); "
                       f"create it deliberately with `harness check {run_dir} --update-reference --against {against}`")


def _same_protocol(ref_dir: Path, run_dir: Path) -> None:
    a = json.loads((ref_dir / MANIFEST).read_text())
    b = json.loads((run_dir / MANIFEST).read_text())
    for k in ("suite", "suite_version", "profile"):
        if a.get(k) != b.get(k):
            raise HarnessError(f"refusing to compare runs with different {k}: reference {ref_dir} has "
                               f"{a.get(k)!r}, run {run_dir} has {b.get(k)!r}; compare runs of the same "
                               "suite version and profile (or update the reference deliberately)")


def _key(row) -> tuple:
    return tuple(None if (isinstance(getattr(row, k), float) and getattr(row, k) != getattr(row, k))
                 else getattr(row, k) for k in CELL_KEY)


def compare_runs(ref_dir: Path, run_dir: Path, alpha: float = ALPHA) -> list[CellCheck]:
    from scipy.stats import fisher_exact

    _same_protocol(Path(ref_dir), Path(run_dir))
    ref = {_key(r): r for r in cells_from_runs([ref_dir]).itertuples()}
    new = {_key(r): r for r in cells_from_runs([run_dir]).itertuples()}
    shared = [k for k in ref if k in new]
    success, metric = [], []
    for k in shared:
        a, b = ref[k], new[k]
        if k[-1] == "success_rate":
            p = fisher_exact([[int(b.successes), int(b.n - b.successes)], [int(a.successes), int(a.n - a.successes)]],
                             alternative="less")[1]
            success.append((k, a, b, float(p)))
        elif k[-1] in METRIC_TOLERANCE:
            higher, tol = METRIC_TOLERANCE[k[-1]]
            worse = (a.value - b.value) if higher else (b.value - a.value)
            metric.append(CellCheck(k, a.value, b.value, int(a.n), int(b.n), None, None, worse > tol,
                                    f"worse by {worse:.4g} (tolerance {tol})" if worse > tol else "within tolerance"))
    # Holm-Bonferroni: walk p-values upward; reject while p <= alpha / (m - i).
    order = sorted(range(len(success)), key=lambda i: success[i][3])
    m = len(success)
    rejected, thresholds = set(), {}
    still = True
    for rank, i in enumerate(order):
        thr = alpha / (m - rank)
        thresholds[i] = thr
        if still and success[i][3] <= thr:
            rejected.add(i)
        else:
            still = False
    out = []
    for i, (k, a, b, p) in enumerate(success):
        reg = i in rejected
        out.append(CellCheck(k, a.value, b.value, int(a.n), int(b.n), p, thresholds[i], reg,
                             f"significantly lower (p = {p:.3g} <= {thresholds[i]:.3g})" if reg
                             else f"not significantly lower (p = {p:.3g})"))
    return out + metric


def format_checks(checks: list[CellCheck]) -> str:
    if not checks:
        return "no cells in common between the run and the reference"
    lines = []
    for c in checks:
        method, variant, label, task, regime, metric = c.key
        who = label or method
        if metric == "success_rate":
            vals = f"{100 * c.ref:5.1f}% (n={c.ref_n}) -> {100 * c.new:5.1f}% (n={c.new_n})"
        else:
            vals = f"{metric} {c.ref:.4g} -> {c.new:.4g}"
        lines.append(f"[{'REGRESSION' if c.regression else 'ok        '}] {who} | {task} | {regime}: {vals}  {c.why}")
    bad = sum(c.regression for c in checks)
    lines.append(f"{len(checks)} cells compared, {bad} regression(s) "
                 f"(success: one-sided Fisher exact, Holm-corrected, alpha {ALPHA}; metrics: stated tolerances)")
    return "\n".join(lines)


def update_reference(run_dir: Path, against: Path) -> Path:
    """Copy a run's manifest and episode log into the reference folder (a deliberate act)."""
    run_dir = Path(run_dir)
    man = json.loads((run_dir / MANIFEST).read_text())
    against = Path(against)
    dest = against if (against / MANIFEST).is_file() else against / man["suite"]
    dest.mkdir(parents=True, exist_ok=True)
    for name in (MANIFEST, EPISODES):
        shutil.copyfile(run_dir / name, dest / name)
    return dest
