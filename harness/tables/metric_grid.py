"""Tables of one value per (method, metric): 4D generation quality and OOD depth."""

from __future__ import annotations

from harness.results import ResultSet
from harness.tables.base import Num, Rendered, Skipped, Table, booktabs, column_label, mark_best, md_table, \
    source_note, table_env
from harness.tables.query import columns, of_column, select

# metric: (heading, digits, higher is better)
METRICS = {
    "psnr": (r"PSNR $\uparrow$", 3, True), "ssim": (r"SSIM $\uparrow$", 3, True),
    "fvd": (r"FVD $\downarrow$", 0, False), "absrel": (r"AbsRel $\downarrow$", 3, False),
    "delta1": (r"$\delta_1$ $\uparrow$", 3, True), "delta2": (r"$\delta_2$ $\uparrow$", 3, True),
    "chamfer_l1": (r"Chamfer $L_1$ $\downarrow$", 3, False),
}
MD_HEAD = {"psnr": "PSNR ↑", "ssim": "SSIM ↑", "fvd": "FVD ↓", "absrel": "AbsRel ↓", "delta1": "δ1 ↑",
           "delta2": "δ2 ↑", "chamfer_l1": "Chamfer-L1 ↓"}


# Our runs' Chamfer-L1 is in metres on tabletop scenes (a few mm): one more digit than the paper prints.
RUN_DIGITS = {"chamfer_l1": 4}


def run_caption() -> str:
    """The conventions behind a run's numbers (harness/metrics4d.py), for the caption."""
    return ("PSNR and SSIM on 8-bit RGB (data range 255; SSIM with an 11-pixel Gaussian window, sigma 1.5), "
            "per generated frame (frame 0 is the given one) then averaged; AbsRel and $\\delta$ on the camera z "
            "of the generated pointmap against the simulator's depth, no scale alignment; Chamfer-L1 (m) on "
            "2,048 sampled valid pixels per frame, mean of accuracy and completeness. Means over held-out episodes "
            "(the simulator's recordings from test seeds). FVD: missing unless the standard I3D is given "
            "(`--i3d`), never replaced by another network.")


class MetricGridTable(Table):
    metrics: tuple[str, ...]
    regime: str  # the paper set's regime
    run_regime: str  # our runs' regime for the same table
    run_methods: tuple[str, ...] | None = None  # the methods of a run the table shows (None: all)
    with_spread: bool = False  # runs: "mean ± std over episodes"
    paper_order: list[str]
    rule_before: tuple[str, ...] = ()  # methods preceded by a \midrule, as in the paper
    suites = ("gen4d",)
    caption_text: str
    run_caption_text: str = ""

    def build(self, rs: ResultSet) -> Rendered | Skipped:
        runs = rs.kind == "runs"
        regime = self.run_regime if runs else self.regime
        df = select(rs, list(self.metrics), self.suites, (regime,))
        if runs and self.run_methods is not None and len(df):
            df = df[df["method"].isin(self.run_methods)]
        cols = columns(df, self.paper_order if not runs else None, variant=False) if len(df) else []
        if not cols:
            return Skipped(self.name, f"needs {', '.join(self.metrics)} cells in regime `{regime}`"
                           + (f" from a `{self.suites[0]}` suite run" if runs else ""))
        grid = []
        for c in cols:
            d = of_column(df, c)
            row = []
            for m in self.metrics:
                digits = RUN_DIGITS.get(m, METRICS[m][1]) if runs else METRICS[m][1]
                value, spread = _pooled(d[d["metric"] == m], runs)
                row.append(Num(value, digits, pad=False, spread=spread if self.with_spread else None))
            grid.append(row)
        for j, m in enumerate(self.metrics):
            mark_best([r[j] for r in grid], higher_is_better=METRICS[m][2])
        body, md, values, missing = [], [], {}, False
        for c, row in zip(cols, grid):
            if c.method in self.rule_before and body:
                body.append(r"\midrule")
            lab, mlab = column_label(rs, c.method, c.label)
            body.append([lab] + [n.latex() for n in row])
            md.append([mlab] + [n.md() for n in row])
            for m, n in zip(self.metrics, row):
                missing |= n.value is None
                if n.value is not None:
                    values[(c.method, m)] = (n.shown(), n.bold)
        text = (self.run_caption_text + " " + run_caption()) if runs else self.caption_text
        caption = r"\small\textbf{" + self.title.replace("%", r"\%") + ".} " + text + r" \textbf{Bold}: best per metric."
        if self.with_spread and runs:
            caption += r" $\pm$: standard deviation over episodes."
        if missing:
            caption += " - : the method does not produce that output (no value published or measured)."
        caption += " " + source_note(rs)
        tex = table_env(self.label, caption, booktabs("l" + "c" * len(self.metrics),
                                                      ["Methods"] + [METRICS[m][0] for m in self.metrics], body))
        mdt = f"**{self.title}.** {source_note(rs)}\n\n" + md_table(["Method"] + [MD_HEAD[m] for m in self.metrics], md)
        return Rendered(self.name, tex, mdt + "\n", values)


def _pooled(d, runs: bool) -> tuple[float | None, float | None]:
    """A column's value of one metric: the paper's cell as published; a run's mean over its per-task
    cells weighted by episodes, with the standard deviation over all their episodes."""
    if not len(d):
        return None, None
    if not runs:
        return float(d["value"].iloc[0]), None
    n = d["n"].astype(float).to_numpy()
    m = d["value"].astype(float).to_numpy()
    mean = float((n * m).sum() / n.sum())
    if "std" not in d.columns or n.sum() < 2:
        return mean, None
    s = d["std"].astype(float).fillna(0.0).to_numpy()
    var = (((n - 1) * s ** 2).sum() + (n * (m - mean) ** 2).sum()) / (n.sum() - 1)
    return mean, float(var ** 0.5)


class Gen4DTable(MetricGridTable):
    name = "gen4d"
    label = "tab:4dgen_quantitative"
    title = "4D robot scene generation"
    metrics = ("psnr", "ssim", "fvd", "absrel", "delta1", "chamfer_l1")
    regime = "gen"
    run_regime = "id"
    paper_order = ["tesseract", "4dnex", "lvp", "wan2.1-14b", "pointaction+streamvggt", "pointaction"]
    rule_before = ("pointaction+streamvggt",)
    caption_text = ("Held-out trajectories (paper: 300 each from DROID and BridgeData V2); depth metrics on "
                    "the z axis; Chamfer-L1 in the Occupancy-Networks convention (mean of accuracy and completeness).")
    run_caption_text = ("Held-out episodes of the seen tasks; every baseline is a stand-in trained here on the same "
                        "corpus and split; Persistence repeats the given first frame (the floor).")


class OODDepthTable(MetricGridTable):
    name = "ood_depth"
    label = "tab:ood_recon"
    title = "OOD 4D reconstruction against simulator ground-truth depth"
    metrics = ("absrel", "delta1", "delta2", "chamfer_l1")
    regime = "ood-depth"
    run_regime = "ood-env"
    # PointAction's generated XYZ next to the post-hoc estimator on its generated RGB
    run_methods = ("cascade-depth", "pointaction")
    with_spread = True
    paper_order = ["megasam-on-ours", "da3-on-ours", "pointaction"]
    rule_before = ("pointaction",)
    caption_text = "Generated XYZ against depth estimators run on the generated RGB."
    run_caption_text = ("Held-out episodes of the seen tasks in scenes of unseen appearance (`ood-env`): PointAction's "
                        "generated XYZ against a post-hoc depth network (a stand-in for Depth-Anything-3) run on the "
                        "same generated RGB, both against the simulator's depth.")
