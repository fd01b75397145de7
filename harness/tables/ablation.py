"""Decoder-input ablation: one row per PointAction variant, success (%) in ID and OOD-Env."""

from __future__ import annotations

from harness.results import ResultSet
from harness.tables.base import Num, Rendered, Skipped, Table, booktabs, mark_best, md_table, md_text, \
    source_note, table_env, tex_escape
from harness.tables.query import columns, regime_average, select

# Paper rows, in order; a rule separates the modality block from the point-source block.
VARIANTS = [("rgb", "RGB Only"), ("rgb+xyz-robot", "RGB + XYZ (Robot Only)"), None,
            ("xyz-scene", "XYZ Only -- Full Scene"), ("xyz-robot+scene", "XYZ Only -- Robot + Scene"),
            ("xyz-robot-da3", "XYZ Only -- Robot Only (DA3 source)"),
            ("xyz-robot", r"\textbf{XYZ Only -- Robot Only (Ours)}")]
# In our runs the post-hoc depth network is a small model trained here, not Depth-Anything-3.
RUN_LABELS = {"xyz-robot-da3": "XYZ Only -- Robot Only (post-hoc depth, stand-in for DA3)"}
SUITES = ("ablation",)


class AblationTable(Table):
    name = "ablation"
    label = "tab:ablation"
    title = "Ablation on action decoder inputs"

    def build(self, rs: ResultSet) -> Rendered | Skipped:
        df = select(rs, "success_rate", SUITES, ("id", "ood-env"))
        df = df[df["method"] == "pointaction"] if len(df) else df
        cols = columns(df, variant=False) if len(df) else []
        by_variant = {c.variant: c for c in cols if c.variant}
        if not by_variant:
            return Skipped(self.name, "needs success_rate cells of `pointaction` variants (rgb, xyz-robot, ...) "
                           "in regimes id / ood-env" + (" from an `ablation` suite run" if rs.kind == "runs" else ""))
        rows: list = []
        known = {v[0] for v in VARIANTS if v}
        order = list(VARIANTS) + [(v, tex_escape(by_variant[v].label or v)) for v in by_variant if v not in known]
        for item in order:
            if item is None:
                rows.append(None)
                continue
            var, lab = item
            if var not in by_variant:
                continue
            if rs.kind == "runs":
                lab = RUN_LABELS.get(var, lab)
            c = by_variant[var]
            rows.append((var, lab, [regime_average(df, c, r)[0] for r in ("id", "ood-env")]))
        data = [r for r in rows if r is not None]
        grids = [[Num(None if v is None else 100 * v, 1) for v in vals] for _, _, vals in data]
        # Best among the paper's rows: an extra row such as the oracle-4d ceiling is not a contender.
        contenders = [g for (var, _, _), g in zip(data, grids) if var in known]
        for j in range(2):
            mark_best([g[j] for g in contenders])
        body, md, values, it = [], [], {}, iter(grids)
        for r in rows:
            if r is None:
                if body and not isinstance(body[-1], str):
                    body.append(r"\midrule")
                continue
            var, lab, _ = r
            g = next(it)
            body.append([lab] + [n.latex() for n in g])
            md.append([md_text(lab)] + [n.md() for n in g])
            values[(var, "id")], values[(var, "ood-env")] = (g[0].shown(), g[0].bold), (g[1].shown(), g[1].bold)
        if isinstance(body[-1], str):
            body.pop()
        caption = (r"\small\textbf{" + self.title.replace("%", r"\%") + r".} Success rates (\%) averaged over the seen tasks, per "
                   r"decoder input. \textbf{Bold} marks the best per column. " + source_note(rs))
        tex = table_env(self.label, caption, booktabs("l c c", ["Decoder Input", r"Success Rates (ID) $\uparrow$",
                                                                r"Success Rates (OOD-Env) $\uparrow$"], body))
        mdt = f"**{self.title}.** {source_note(rs)}\n\n" + md_table(["Decoder Input", "Success (ID) ↑",
                                                                     "Success (OOD-Env) ↑"], md)
        return Rendered(self.name, tex, mdt + "\n", values)
