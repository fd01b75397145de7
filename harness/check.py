"""`harness check RUN --against DIR`: regression check of a run against a committed reference.

Cells present in both runs are compared (same method, variant, label, task, regime, metric). A
comparison across suite versions or profiles is refused: the cells would not measure the same thing.

Success rates: one family of tests per comparison, family-wise error rate ALPHA = 0.05.
- Cell tests: for each cell a one-sided Fisher exact test of H1 "the new success rate is lower than
  the reference's" on the 2x2 table of episode counts.
- Pooled tests: for each method entry (method, variant, label) with more than one cell, the same test
  on its successes and episodes summed over all its cells present in both runs. At ci size (1-5
  episodes a cell) a cell test cannot reach significance even at a total collapse; the pooled test
  can. Both runs have the same cells with the same episodes a cell (same suite version and profile),
  so under H0 "no cell got worse" the pooled counts spread no more than the Fisher test assumes
  (per-cell rates that differ only shrink the variance of a sum): the pooled test is valid, if
  conservative.
- Multiplicity: Holm over the family, with Tarone's refinement for discrete tests: a test whose
  p-value at a total collapse (the new run at 0 successes, at its n) is above alpha can never be
  significant, so it is left out of the family (m counts only the others) and reported as unable to
  detect a collapse. That depends on the reference and the run's n only, never on the new successes,
  so leaving it out costs no error control.
- Power: for each test the smallest drop it detects: the largest new success count whose p-value is
  <= alpha / m, Holm's level at rank 1, which is enough whatever the other tests do. A collapse of one
  method alone is reported iff one of its tests has p <= alpha / m at 0 successes (Holm's first step
  then rejects it), which is the rule behind "can detect a collapse" for a test and for a method.

Metrics (METRIC_CHECKS: only metrics that runs log): a cell regresses when the new mean is worse than
the reference's by more than the metric's tolerance, its smallest detectable worsening. A metric's
floors are what broken policies score on the same episodes (one that does nothing, one blind to its
observation); the check can detect a collapse only if the reference is better than every floor by
more than the tolerance (a cell whose reference is no better than blind cannot tell a broken method).

The output ends with a warning for each method entry for which no test can detect a collapse.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from harness.core.errors import HarnessError
from harness.results import cells_from_runs
from harness.store import EPISODES, MANIFEST

ALPHA = 0.05
SUCCESS = "success_rate"
CELL_KEY = ["method", "variant", "label", "task", "regime", "metric"]


@dataclass(frozen=True)
class MetricSpec:
    higher_is_better: bool
    tolerance: float  # in the metric's unit: the smallest worsening that counts as a regression
    # metrics logged by the same episodes, each what a broken policy scores, with what that policy is
    floors: tuple[tuple[str, str], ...] = ()


METRIC_CHECKS = {
    # metres: mean distance between the ee positions of the policy's first ee_pose chunk and the
    # scripted expert's chunk from the same seed; floors: the same for a policy that holds its pose and
    # for one that plays the mean of the training seeds' expert chunks whatever it sees.
    # tolerance: twice the largest spread of a cell's mean over three training seeds at the ablation's ci
    # size (0.0094 m; results/reference/ci/NOTES.md).
    "action_error": MetricSpec(higher_is_better=False, tolerance=0.02,
                               floors=(("action_error_hold", "holding still"),
                                       ("action_error_blind", "the mean demo played blind"))),
    # metres: the replay regime's route error (harness/episode_metrics.path_error), as action_error.
    "path_error": MetricSpec(higher_is_better=False, tolerance=0.02,
                             floors=(("path_error_hold", "holding still"),
                                     ("path_error_blind", "the mean demo played blind"))),
    # The gen4d suite's scores of a generated rollout against the recording (harness/metrics4d.py); floor:
    # the same for a blank rollout (mid-grey frames, every point at the scene's centre: harness/gen4d.py),
    # what a collapsed world model scores. Tolerances: twice the largest spread of a ci cell's mean over
    # three training seeds (0, 1000, 2000; results/reference/ci/NOTES.md), as for action_error.
    "psnr": MetricSpec(higher_is_better=True, tolerance=3.7, floors=(("psnr_blank", "a blank rollout"),)),
    "ssim": MetricSpec(higher_is_better=True, tolerance=0.19, floors=(("ssim_blank", "a blank rollout"),)),
    "absrel": MetricSpec(higher_is_better=False, tolerance=1.25, floors=(("absrel_blank", "a blank rollout"),)),
    "chamfer_l1": MetricSpec(higher_is_better=False, tolerance=0.25,
                             floors=(("chamfer_l1_blank", "a blank rollout"),)),
}
FLOORS = {f for s in METRIC_CHECKS.values() for f, _ in s.floors}  # properties of task and seeds: not checked


@dataclass(frozen=True)
class CellCheck:
    key: tuple  # (method, variant, label, task, regime, metric); a pooled test has task = regime = None
    ref: float
    new: float
    ref_n: int
    new_n: int
    p_value: float | None  # success tests
    threshold: float | None  # Holm threshold at this test's rank (None: not in the Holm family)
    regression: bool
    why: str
    pooled_cells: int = 0  # > 0: a pooled test over that many cells of one method entry
    pooled_entries: int = 0  # > 0: a pooled test over every cell of that many entries of one method
    in_family: bool = True  # False: left out of the Holm family, it cannot detect a collapse
    detectable: str = ""  # the smallest drop (success) or worsening (metric) it detects, in words
    detects_collapse: bool = False  # would a collapse of its method alone make it fail?
    checked: bool = True  # False: a metric with no entry in METRIC_CHECKS

    @property
    def method_entry(self) -> tuple:
        return self.key[:3]

    @property
    def whole_method(self) -> bool:
        """A test of all of a method's entries together (e.g. every variant of an ablation)."""
        return self.pooled_entries > 0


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


def _pct(x: float) -> str:
    return f"{100 * x:.1f}".rstrip("0").rstrip(".") + "%"


# --- success rates -------------------------------------------------------------------------------

def fisher_p(new_k: int, new_n: int, ref_k: int, ref_n: int) -> float:
    """One-sided Fisher exact p-value of H1 "the new success rate is lower than the reference's"."""
    from scipy.stats import fisher_exact

    return float(fisher_exact([[new_k, new_n - new_k], [ref_k, ref_n - ref_k]], alternative="less")[1])


def largest_detected(ref_k: int, ref_n: int, new_n: int, level: float) -> int | None:
    """The largest new success count (of new_n) with p <= level; None if not even 0 successes.
    The p-value grows with the new successes, so the scan stops at the first miss."""
    best = None
    for k in range(new_n + 1):
        if fisher_p(k, new_n, ref_k, ref_n) > level:
            break
        best = k
    return best


@dataclass(frozen=True)
class _Test:
    key: tuple
    ref_k: int
    ref_n: int
    new_k: int
    new_n: int
    pooled_cells: int = 0
    pooled_entries: int = 0

    @property
    def p(self) -> float:
        return fisher_p(self.new_k, self.new_n, self.ref_k, self.ref_n)

    @property
    def p_collapse(self) -> float:  # at the new run's n, with no success
        return fisher_p(0, self.new_n, self.ref_k, self.ref_n)


def _pool(key: tuple, ts: list[_Test], **kind: int) -> _Test:
    return _Test(key, sum(t.ref_k for t in ts), sum(t.ref_n for t in ts), sum(t.new_k for t in ts),
                 sum(t.new_n for t in ts), pooled_cells=len(ts), **kind)


def _success_tests(ref: dict, new: dict, shared: list[tuple]) -> list[_Test]:
    """One test per cell, one pooled per method entry with more than one cell, and one pooled per
    method with more than one entry (an ablation's variants: where each row succeeds too rarely at ci
    size for a test of its own, all of them together can still fall from somewhere)."""
    cells = [_Test(k, int(ref[k].successes), int(ref[k].n), int(new[k].successes), int(new[k].n))
             for k in shared if k[-1] == SUCCESS]
    by_entry: dict[tuple, list[_Test]] = {}
    for t in cells:
        by_entry.setdefault(t.key[:3], []).append(t)
    pooled = [_pool(entry + (None, None, SUCCESS), ts) for entry, ts in by_entry.items() if len(ts) > 1]
    by_method: dict[str, list[tuple]] = {}
    for entry in by_entry:
        by_method.setdefault(entry[0], []).append(entry)
    whole = [_pool((m, None, None, None, None, SUCCESS), [t for e in entries for t in by_entry[e]],
                   pooled_entries=len(entries)) for m, entries in by_method.items() if len(entries) > 1]
    return cells + pooled + whole


def holm(pvalues: list[float], alpha: float) -> tuple[list[bool], list[float]]:
    """Holm's step-down: walk the p-values upward, reject while p <= alpha / (m - rank).
    Returns (rejected, threshold at each test's rank), in the order given."""
    m = len(pvalues)
    rejected, thresholds = [False] * m, [0.0] * m
    still = True
    for rank, i in enumerate(sorted(range(m), key=lambda i: pvalues[i])):
        thresholds[i] = alpha / (m - rank)
        still = still and pvalues[i] <= thresholds[i]
        rejected[i] = still
    return rejected, thresholds


def _power(t: _Test, p0: float, level: float | None, alpha: float) -> tuple[str, bool]:
    """(the smallest drop the test detects, in words; whether it detects a collapse on its own)."""
    ref = t.ref_k / t.ref_n
    if t.ref_k == 0:
        return "cannot detect a collapse (the reference has no success to fall from)", False
    if p0 > alpha:
        return f"cannot detect a collapse ({_pct(ref)} of {t.ref_n} -> 0% of {t.new_n} has p = {p0:.3g})", False
    k = largest_detected(t.ref_k, t.ref_n, t.new_n, level)
    if k is None:
        return (f"detects no drop on its own ({_pct(ref)} of {t.ref_n} -> 0% has p = {p0:.3g} > "
                f"alpha/m = {level:.3g}); it can fail only after other tests do"), False
    to = k / t.new_n
    return f"detects a drop to <= {_pct(to)} (from {_pct(ref)}, -{100 * (ref - to):.0f} pp)", True


def _success_checks(tests: list[_Test], alpha: float) -> list[CellCheck]:
    p0 = [t.p_collapse for t in tests]
    family = [i for i, t in enumerate(tests) if p0[i] <= alpha]  # Tarone: the others can never reject
    level = alpha / len(family) if family else None
    rejected, thresholds = holm([tests[i].p for i in family], alpha)
    holm_of = {i: (rejected[j], thresholds[j]) for j, i in enumerate(family)}
    out = []
    for i, t in enumerate(tests):
        p = t.p
        detectable, guards = _power(t, p0[i], level, alpha)
        if i in holm_of:
            reg, thr = holm_of[i]
            why = (f"significantly lower (p = {p:.3g} <= {thr:.3g})" if reg
                   else f"not significantly lower (p = {p:.3g})")
        else:
            reg, thr = False, None
            why = f"p = {p:.3g}, left out of the Holm family"
        out.append(CellCheck(t.key, t.ref_k / t.ref_n, t.new_k / t.new_n, t.ref_n, t.new_n, p, thr, reg, why,
                             pooled_cells=t.pooled_cells, pooled_entries=t.pooled_entries,
                             in_family=i in holm_of, detectable=detectable, detects_collapse=guards))
    return out


# --- metrics -------------------------------------------------------------------------------------

def _worse_by(spec: MetricSpec, ref: float, new: float) -> float:
    return ref - new if spec.higher_is_better else new - ref


def _metric_power(spec: MetricSpec, ref: float, floors: list[tuple[str, float]]) -> tuple[str, bool]:
    """Whether a collapse to any floor would be detected: the closest floor decides."""
    tol = f"detects a worsening > {spec.tolerance:g}"
    if not floors:
        return f"{tol}; no floor in the reference, so whether it detects a collapse is unknown", False
    what, value = min(floors, key=lambda f: _worse_by(spec, ref, f[1]))
    margin = _worse_by(spec, ref, value)
    if margin > spec.tolerance:
        return f"{tol} (the closest floor, {what}, scores {value:.4g}, worse by {margin:.4g})", True
    return (f"cannot detect a collapse ({what} scores {value:.4g}, "
            + (f"within the tolerance {spec.tolerance:g} of" if margin > 0 else "no worse than")
            + f" the reference's {ref:.4g})"), False


def _metric_checks(ref: dict, new: dict, shared: list[tuple]) -> list[CellCheck]:
    out = []
    for k in shared:
        metric = k[-1]
        if metric == SUCCESS or metric in FLOORS:
            continue
        a, b = ref[k], new[k]
        spec = METRIC_CHECKS.get(metric)
        if spec is None:
            out.append(CellCheck(k, a.value, b.value, int(a.n), int(b.n), None, None, False,
                                 "not checked: no tolerance in METRIC_CHECKS", in_family=False,
                                 detectable="not checked", checked=False))
            continue
        floors = [(what, ref[k[:-1] + (f,)].value) for f, what in spec.floors if k[:-1] + (f,) in ref]
        detectable, guards = _metric_power(spec, a.value, floors)
        worse = _worse_by(spec, a.value, b.value)
        reg = worse > spec.tolerance
        why = (f"worse by {worse:.4g} (tolerance {spec.tolerance:g})" if reg
               else f"within tolerance ({worse:+.4g}, tolerance {spec.tolerance:g})")
        out.append(CellCheck(k, a.value, b.value, int(a.n), int(b.n), None, None, reg, why, in_family=False,
                             detectable=detectable, detects_collapse=guards))
    return out


def compare_runs(ref_dir: Path, run_dir: Path, alpha: float = ALPHA) -> list[CellCheck]:
    """Per-cell and pooled success tests (one Holm family), then metric checks."""
    _same_protocol(Path(ref_dir), Path(run_dir))
    ref = {_key(r): r for r in cells_from_runs([ref_dir]).itertuples()}
    new = {_key(r): r for r in cells_from_runs([run_dir]).itertuples()}
    shared = [k for k in ref if k in new]
    # A cell of the reference the run does not have (a method, task or metric that vanished) is a
    # regression too: what is not measured cannot pass.
    missing = [CellCheck(k, ref[k].value, float("nan"), int(ref[k].n), 0, None, None, True,
                         "missing from the run", in_family=False, detectable="-", detects_collapse=True)
               for k in ref if k not in new and k[-1] not in FLOORS]
    return _success_checks(_success_tests(ref, new, shared), alpha) + _metric_checks(ref, new, shared) + missing


# --- output --------------------------------------------------------------------------------------

def _who(entry: tuple) -> str:
    method, variant, label = entry
    return label or (f"{method}/{variant}" if variant else method)


def _where(c: CellCheck) -> str:
    if c.whole_method:
        return f"[all {c.pooled_entries} entries, pooled over {c.pooled_cells} cells]"
    return f"[pooled over {c.pooled_cells} cells]" if c.pooled_cells else f"| {c.key[3]} | {c.key[4]}"


def _line(c: CellCheck) -> str:
    method, variant, label, task, regime, metric = c.key
    tag = ("REGRESSION" if c.regression else "unchecked" if not c.checked
           else "no power" if metric == SUCCESS and not c.in_family else "ok")
    where = _where(c)
    if c.new_n == 0:
        vals = f"{metric} {c.ref:.4g} (n={c.ref_n}) -> no episodes"
    elif metric == SUCCESS:
        vals = f"{_pct(c.ref)} (n={c.ref_n}) -> {_pct(c.new)} (n={c.new_n})"
    else:
        vals = f"{metric} {c.ref:.4g} -> {c.new:.4g} (n={c.new_n})"
    return f"[{tag:<10}] {_who(c.method_entry)} {where}: {vals}  {c.why}; {c.detectable}"


def _collapse_report(checks: list[CellCheck]) -> tuple[list[str], list[str]]:
    """(notes on methods only a pooled test guards, warnings for methods nothing guards)."""
    entries: dict[tuple, list[CellCheck]] = {}
    for c in checks:
        if c.checked and not c.whole_method:
            entries.setdefault(c.method_entry, []).append(c)
    notes = [f"  {c.key[0]}: a collapse of all its {c.pooled_entries} entries together is detected by their "
             f"pooled test ({c.detectable})" for c in checks if c.whole_method and c.detects_collapse]
    warnings = []
    for entry, cs in entries.items():
        who = _who(entry)
        if any(c.detects_collapse and not c.pooled_cells for c in cs):
            continue
        pooled = [c for c in cs if c.detects_collapse and c.pooled_cells]
        if pooled:
            notes.append(f"  {who}: per-cell tests cannot detect a collapse at this n; only its pooled test "
                         f"over {pooled[0].pooled_cells} cells can ({pooled[0].detectable})")
        elif not any(c.key[-1] != SUCCESS for c in cs) and all(c.ref == 0 for c in cs):
            warnings.append(f"  {who}: the reference has no success and no metric to fall from (a floor)")
        else:
            metrics = [c for c in cs if c.key[-1] != SUCCESS]
            success = [c for c in cs if c.key[-1] == SUCCESS]
            best = metrics + ([c for c in success if c.pooled_cells] or success[:1])  # one reason a kind
            warnings.append(f"  the reference cannot detect a collapse of {who}: "
                            + "; ".join(dict.fromkeys(c.detectable for c in best)))
    return notes, warnings


def format_checks(checks: list[CellCheck], alpha: float = ALPHA) -> str:
    if not checks:
        return "no cells in common between the run and the reference"
    cells = [c for c in checks if not c.pooled_cells]
    pooled = [c for c in checks if c.pooled_cells]
    lines = [_line(c) for c in cells + pooled]
    success = [c for c in checks if c.key[-1] == SUCCESS]
    family = [c for c in success if c.in_family]
    metrics = [c for c in checks if c.key[-1] != SUCCESS and c.checked]
    level = f" (rank-1 level alpha/m = {alpha / len(family):.3g})" if family else ""
    lines.append(f"{len(cells)} cells compared, {sum(c.regression for c in checks)} regression(s)")
    whole = sum(c.whole_method for c in pooled)
    lines.append(f"success: {len(success)} one-sided Fisher exact tests ({len(success) - len(pooled)} per cell, "
                 f"{len(pooled) - whole} pooled per method entry, {whole} per method over its entries); "
                 f"{len(success) - len(family)} left out as unable to detect a collapse (Tarone); Holm over the "
                 f"other m = {len(family)} at alpha {alpha}{level}")
    if metrics:
        lines.append(f"metrics: {len(metrics)} check(s) at the tolerances in METRIC_CHECKS")
    unchecked = sorted({c.key[-1] for c in checks if not c.checked})
    if unchecked:
        lines.append(f"not checked (no tolerance in METRIC_CHECKS): {', '.join(unchecked)}")
    notes, warnings = _collapse_report(checks)
    if notes:
        lines += ["pooled tests guard:", *notes]
    if warnings:
        lines += [f"WARNING: no test can detect a collapse of {len(warnings)} method entr"
                  f"{'y' if len(warnings) == 1 else 'ies'}:", *warnings]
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
