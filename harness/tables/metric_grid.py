"""Tables of one value per (method, metric): 4D generation quality and OOD depth."""

from __future__ import annotations

from harness.results import ResultSet
from harness.tables.base import Num, Rendered, Skipped, Table, booktabs, column_label, mark_best, md_table, \
    source_note, table_env
from harness.tables.query import columns, select

# metric: (heading, digits, higher is better)
METRICS = {
    "psnr": (r"PSNR $\uparrow$", 3, True), "ssim": (r"SSIM $\uparrow$", 3, True),
    "fvd": (r"FVD $\downarrow$", 0, False), "absrel": (r"AbsRel $\downarrow$", 3, False),
    "delta1": (r"$\delta_1$ $\uparrow$", 3, True), "delta2": (r"$\delta_2$ $\uparrow$", 3, True),
    "chamfer_l1": (r"Chamfer $L_1$ $\downarrow$", 3, False),
}
MD_HEAD = {"psnr": "PSNR ↑", "ssim": "SSIM ↑", "fvd": "FVD ↓", "absrel": "AbsRel ↓", "delta1": "δ1 ↑",
           "delta2": "δ2 ↑", "chamfer_l1": "Chamfer-L1 ↓"}


class MetricGridTable(Table):
    metrics: tuple[str, ...]
    regime: str
    paper_order: list[str]
    rule_before: tuple[str, ...] = ()  # methods preceded by a \midrule, as in the paper
    suites = ("gen4d",)
    caption_text: str

    def build(self, rs: ResultSet) -> Rendered | Skipped:
        df = select(rs, list(self.metrics), self.suites, (self.regime,))
        cols = columns(df, self.paper_order if rs.kind == "paper" else None) if len(df) else []
        if not cols:
            return Skipped(self.name, f"needs {', '.join(self.metrics)} cells in regime `{self.regime}`"
                           + (f" from a `{self.suites[0]}` suite run" if rs.kind == "runs" else ""))
        grid = []
        for c in cols:
            d = df[(df["method"] == c.method)]
            row = []
            for m in self.metrics:
                v = d[d["metric"] == m]["value"]
                row.append(Num(float(v.iloc[0]) if len(v) else None, METRICS[m][1], pad=False))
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
        caption = r"\small\textbf{" + self.title.replace("%", r"\%") + ".} " + self.caption_text + r" \textbf{Bold}: best per metric."
        if missing:
            caption += " - : the method does not produce that output (no value published or measured)."
        caption += " " + source_note(rs)
        tex = table_env(self.label, caption, booktabs("l" + "c" * len(self.metrics),
                                                      ["Methods"] + [METRICS[m][0] for m in self.metrics], body))
        mdt = f"**{self.title}.** {source_note(rs)}\n\n" + md_table(["Method"] + [MD_HEAD[m] for m in self.metrics], md)
        return Rendered(self.name, tex, mdt + "\n", values)


class Gen4DTable(MetricGridTable):
    name = "gen4d"
    label = "tab:4dgen_quantitative"
    title = "4D robot scene generation"
    metrics = ("psnr", "ssim", "fvd", "absrel", "delta1", "chamfer_l1")
    regime = "gen"
    paper_order = ["tesseract", "4dnex", "lvp", "wan2.1-14b", "pointaction+streamvggt", "pointaction"]
    rule_before = ("pointaction+streamvggt",)
    caption_text = ("Held-out trajectories (paper: 300 each from DROID and BridgeData V2); depth metrics on "
                    "the z axis; Chamfer-L1 in the Occupancy-Networks convention (mean of accuracy and completeness).")


class OODDepthTable(MetricGridTable):
    name = "ood_depth"
    label = "tab:ood_recon"
    title = "OOD 4D reconstruction against simulator ground-truth depth"
    metrics = ("absrel", "delta1", "delta2", "chamfer_l1")
    regime = "ood-depth"
    paper_order = ["megasam-on-ours", "da3-on-ours", "pointaction"]
    rule_before = ("pointaction",)
    caption_text = "Generated XYZ against depth estimators run on the generated RGB."
