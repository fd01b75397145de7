"""Main simulation table: average success (%) per regime, one column per method."""

from __future__ import annotations

from harness.results import ResultSet
from harness.tables.base import Num, Rendered, Skipped, Table, booktabs, column_label, mark_best, md_table, \
    source_note, table_env
from harness.tables.query import columns, regime_average, select, success_interval

PAPER_ORDER = ["gr00t-n1.7", "pi0.5", "vpp", "cosmos-policy", "pointaction"]
REGIMES = [("id", "ID ({n} seen tasks)"), ("ood-env", "OOD-Env ({n} seen tasks)"),
           ("ood-task", "OOD-Task ({n} unseen tasks)")]
SUITES = ("simulation",)


class SimulationTable(Table):
    name = "simulation"
    label = "tab:simulation"
    title = "Average success rates (%) across the three ID/OOD regimes"

    def build(self, rs: ResultSet) -> Rendered | Skipped:
        df = select(rs, "success_rate", SUITES, tuple(r for r, _ in REGIMES))
        # A run's columns include its variant rows (PointAction's oracle-4d ceiling).
        cols = columns(df, PAPER_ORDER if rs.kind == "paper" else None,
                       variant=None if rs.kind == "paper" else False) if len(df) else []

        def iv(c, regime, tasks=None):  # intervals for our runs; the paper's tables print none
            return success_interval(df, c, regime, tasks) if rs.kind == "runs" else None
        if not cols:
            return Skipped(self.name, "needs success_rate cells in regimes id / ood-env / ood-task"
                           + (" from a `simulation` suite run" if rs.kind == "runs" else ""))
        heads = [column_label(rs, c.method, c.label) for c in cols]
        body_tex, body_md, values = [], [], {}
        agg_cols = set()
        for regime, row_fmt in REGIMES:
            cells = [regime_average(df, c, regime) for c in cols]
            n_tasks = max((k for _, k, _ in cells), default=0)
            label = row_fmt.format(n=n_tasks) if n_tasks else row_fmt.split(" (")[0]
            nums = [Num(None if v is None else 100 * v, 1, interval=iv(c, regime))
                    for c, (v, _, _) in zip(cols, cells)]
            mark_best(nums)
            agg_cols |= {i for i, (_, _, a) in enumerate(cells) if a}
            body_tex.append([label] + [n.latex() for n in nums])
            body_md.append([label] + [n.md() for n in nums])
            for c, n in zip(cols, nums):
                if n.value is not None:
                    values[(regime, c.method)] = (n.shown(), n.bold)
        missing = any(v is None for v, _, _ in (regime_average(df, c, r) for c in cols for r, _ in REGIMES))
        caption = (r"\small\textbf{" + self.title.replace("%", r"\%") + ".} Averages of the per-task cells "
                   "(100 rollouts per method, task and regime in the paper's protocol) where per-task "
                   "numbers exist")
        if agg_cols:
            caption += "; " + ", ".join(heads[i][0] for i in sorted(agg_cols)) + \
                " are published only as averages"
        caption += r". \textbf{Bold} marks the best result per row."
        if rs.kind == "runs":
            caption += (" In brackets: the Wilson 95 \\% interval of the successes pooled over the regime's "
                        "tasks (equal episodes per task, so the pooled rate is the average).")
        if missing:
            caption += " - marks a cell with no results."
        caption += " " + source_note(rs)
        tex = table_env(self.label, caption, booktabs("l " + "c" * len(cols),
                                                      [r"\textbf{Setting}"] + [h for h, _ in heads], body_tex))
        md = f"**{self.title}.** {source_note(rs)}\n\n" + md_table(["Setting"] + [m for _, m in heads], body_md)
        return Rendered(self.name, tex, md + "\n", values)
