"""Per-task simulation table: seen tasks (ID | OOD-Env) and unseen tasks (OOD-Task), with averages
computed from the per-task cells."""

from __future__ import annotations

from harness.results import ResultSet
from harness.tables.base import Num, Rendered, Skipped, Table, column_label, mark_best, md_table, md_text, \
    source_note, table_env
from harness.tables.query import cell_value, columns, select, short_task, success_interval

PAPER_ORDER = ["gr00t-n1.5", "pi0", "vpp", "cosmos-policy", "pointaction"]
SUITES = ("simulation",)


class PerTaskTable(Table):
    name = "per_task"
    label = "tab:simulation_per_task"
    title = "Per-task success rates (%) across the three ID/OOD regimes"

    def build(self, rs: ResultSet) -> Rendered | Skipped:
        df = select(rs, "success_rate", SUITES, ("id", "ood-env", "ood-task"))
        df = df[~df["aggregate"].astype(bool)] if len(df) else df
        # A run's columns include its variant rows (PointAction's oracle-4d ceiling).
        cols = columns(df, PAPER_ORDER if rs.kind == "paper" else None,
                       variant=None if rs.kind == "paper" else False) if len(df) else []

        def iv(c, regime, tasks=None):  # intervals for our runs; the paper's tables print none
            return success_interval(df, c, regime, tasks) if rs.kind == "runs" else None
        if not cols:
            return Skipped(self.name, "needs per-task success_rate cells (not aggregates) in regimes "
                           "id / ood-env / ood-task" + (" from a `simulation` suite run" if rs.kind == "runs" else ""))
        seen = list(dict.fromkeys(df[df["regime"].isin(["id", "ood-env"])]["task"]))
        unseen = list(dict.fromkeys(df[df["regime"] == "ood-task"]["task"]))
        heads = [column_label(rs, c.method, c.label) for c in cols]
        ncol = len(cols) + 1
        tex = [r"\begin{tabular}{l " + "c" * len(cols) + "}", r"\toprule",
               " & ".join([r"\textbf{Task}"] + [h for h, _ in heads]) + r" \\", r"\midrule"]
        md = []
        values: dict = {}
        missing = False

        def pair_row(name: str, pairs: list[tuple[Num, Num]]) -> None:
            mark_best([a for a, _ in pairs])
            mark_best([b for _, b in pairs])
            tex.append(" & ".join([name] + [rf"{a.latex()} $\mid$ {b.latex()}" for a, b in pairs]) + r" \\")
            md.append([md_text(name)] + [f"{a.md()} ∣ {b.md()}" for a, b in pairs])
            key = name.replace(r"\textbf{", "").replace("}", "")
            for c, (a, b) in zip(cols, pairs):
                values[(key, c.method, "id")] = (a.shown(), a.bold)
                values[(key, c.method, "ood-env")] = (b.shown(), b.bold)

        def single_row(name: str, nums: list[Num]) -> None:
            mark_best(nums)
            tex.append(" & ".join([name] + [n.latex() for n in nums]) + r" \\")
            md.append([md_text(name)] + [n.md() for n in nums])
            key = name.replace(r"\textbf{", "").replace("}", "")
            for c, n in zip(cols, nums):
                values[(key, c.method, "ood-task")] = (n.shown(), n.bold)

        def pct(v):
            return None if v is None else 100 * v

        if seen:
            head = r"\textit{Seen tasks --- ID\,$\mid$\,OOD-Env}"
            tex.append(rf"\multicolumn{{{ncol}}}{{l}}{{{head}}} \\")
            md.append([md_text(head)] + [""] * len(cols))
            sums = [[[], []] for _ in cols]
            for t in seen:
                pairs = []
                for i, c in enumerate(cols):
                    a, b = cell_value(df, c, t, "id"), cell_value(df, c, t, "ood-env")
                    missing |= a is None or b is None
                    if a is not None:
                        sums[i][0].append(a)
                    if b is not None:
                        sums[i][1].append(b)
                    pairs.append((Num(pct(a), 0, interval=iv(c, "id", [t])),
                                  Num(pct(b), 0, interval=iv(c, "ood-env", [t]))))
                pair_row(short_task(t), pairs)
            tex.append(rf"\cmidrule(lr){{1-{ncol}}}")
            avg = [(Num(100 * sum(a) / len(a) if a else None, 1, pad=False,
                        interval=iv(c, "id", seen)),
                    Num(100 * sum(b) / len(b) if b else None, 1, pad=False,
                        interval=iv(c, "ood-env", seen))) for c, (a, b) in zip(cols, sums)]
            pair_row(r"\textbf{Seen-task Avg.}", avg)
        if unseen:
            if seen:
                tex.append(r"\midrule")
            head = r"\textit{Unseen tasks --- OOD-Task (zero-shot)}"
            tex.append(rf"\multicolumn{{{ncol}}}{{l}}{{{head}}} \\")
            md.append([md_text(head)] + [""] * len(cols))
            sums2 = [[] for _ in cols]
            for t in unseen:
                nums = []
                for i, c in enumerate(cols):
                    v = cell_value(df, c, t, "ood-task")
                    missing |= v is None
                    if v is not None:
                        sums2[i].append(v)
                    nums.append(Num(pct(v), 0, pad=False, interval=iv(c, "ood-task", [t])))
                single_row(short_task(t), nums)
            tex.append(rf"\cmidrule(lr){{1-{ncol}}}")
            single_row(r"\textbf{Unseen-task Avg.}",
                       [Num(100 * sum(s) / len(s) if s else None, 1, pad=False,
                            interval=iv(c, "ood-task", unseen)) for c, s in zip(cols, sums2)])
        tex += [r"\bottomrule", r"\end{tabular}"]
        caption = (r"\textbf{" + self.title.replace("%", r"\%") + r".} \emph{Top block:} seen tasks, each cell ID\,$\mid$\,OOD-Env; "
                   r"\emph{bottom block:} unseen tasks, OOD-Task. Averages are means of the per-task cells. "
                   r"\textbf{Bold} marks the best result per row (per regime).")
        if rs.kind == "runs":
            caption += " In brackets: Wilson 95 \\% intervals (of the pooled successes, for averages)."
        if missing:
            caption += " - marks a cell with no results."
        caption += " " + source_note(rs)
        md_doc = f"**{self.title}.** {source_note(rs)}\n\n" + md_table(["Task"] + [m for _, m in heads], md)
        return Rendered(self.name, table_env(self.label, caption, "\n".join(tex)), md_doc + "\n", values)
