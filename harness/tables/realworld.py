"""Real-world (cross-embodiment) table: one block per arm, methods as rows, tasks as columns."""

from __future__ import annotations

from harness.results import ResultSet
from harness.tables.base import Num, Rendered, Skipped, Table, column_label, mark_best, md_table, \
    source_note, table_env
from harness.tables.query import cell_value, columns, select, short_task

PAPER_ORDER = ["gr00t-n1.7", "gr00t-n1.5", "pi0.5", "pi0", "pointaction"]
ARM_NAMES = {"real-xarm7": "xArm7", "real-yam": "YAM", "replay-xarm7": "xArm7 (replay)",
             "replay-yam": "YAM-role arm (replay)", "sim-xarm7": "XArm7 in simulation (xArm7's role)",
             "sim-kinova3": "Kinova3 in simulation (YAM's role)"}
# The paper prints xArm7 rates with one decimal and an average column, YAM (20 rollouts) as integers
# without one. Other arms (our runs) get one decimal and an average.
ARM_STYLE = {"real-yam": (0, False)}
SUITES = ("real-replay",)


def arm_task(task: str) -> str:
    """A cell's task as "<arm>/<Task>": real trials are named so; a simulated arm's task
    ("robosuite/Lift@xarm7") becomes "sim-xarm7/Lift"."""
    if "@" in task:
        name, robot = task.split("@", 1)
        return f"sim-{robot}/{short_task(name)}"
    return task


class RealWorldTable(Table):
    name = "realworld"
    label = "tab:realworld_combined"
    title = "Cross-embodiment evaluation on arms unseen during 4D-video pretraining"

    def build(self, rs: ResultSet) -> Rendered | Skipped:
        # Real trials (regime real, tasks "real-<arm>/<Task>"), and our runs' simulated episodes on the unseen
        # arms (regime id, tasks "<sim>/<Task>@<arm>"), one block per arm either way.
        df = select(rs, "success_rate", SUITES, ("real", "id") if rs.kind == "runs" else ("real",))
        df = df[~df["aggregate"].astype(bool)] if len(df) else df
        if len(df):
            df = df.assign(task=[arm_task(t) for t in df["task"]], regime="real")
        if not len(df):
            return Skipped(self.name, "needs per-task success_rate cells in regime `real` (recorded or "
                           "replayed real-robot rollouts" + (", from a `real-replay` suite run)" if rs.kind == "runs" else ")"))
        arms = list(dict.fromkeys(t.split("/", 1)[0] for t in df["task"]))
        blocks_tex, blocks_md, values = [], [], {}
        for k, arm in enumerate(arms):
            d = df[df["task"].str.startswith(arm + "/")]
            tasks = list(dict.fromkeys(d["task"]))
            cols = columns(d, PAPER_ORDER if rs.kind == "paper" else None)
            digits, with_avg = ARM_STYLE.get(arm, (1, True))
            grid: list[list[Num]] = []
            for c in cols:
                vals = [cell_value(d, c, t, "real") for t in tasks]
                row = [Num(None if v is None else 100 * v, digits) for v in vals]
                if with_avg:
                    have = [v for v in vals if v is not None]
                    row.append(Num(100 * sum(have) / len(have) if have else None, 1))
                grid.append(row)
            for j in range(len(grid[0]) if grid else 0):  # best per column
                mark_best([row[j] for row in grid])
            heads = [r"\makecell{" + short_task(t) + "}" for t in tasks] + ([r"\makecell{Avg.}"] if with_avg else [])
            mheads = [short_task(t) for t in tasks] + (["Avg."] if with_avg else [])
            name = ARM_NAMES.get(arm, arm)
            lines = [rf"\textbf{{({chr(97 + k)}) {name}}}\\[2pt]", r"{\small",
                     r"\begin{tabular}{l " + "c " * len(heads) + "}", r"\toprule",
                     " & ".join(["Method"] + heads) + r" \\", r"\midrule"]
            md_rows = []
            for c, row in zip(cols, grid):
                lab, mlab = column_label(rs, c.method, c.label)
                lines.append(" & ".join([lab] + [n.latex() for n in row]) + r" \\")
                md_rows.append([mlab] + [n.md() for n in row])
                for h, n in zip(mheads, row):
                    values[(name, c.method, h)] = (n.shown(), n.bold)
            lines += [r"\bottomrule", r"\end{tabular}}"]
            width = (0.55, 0.45)[k] if len(arms) == 2 else round(1 / len(arms), 2)  # the paper's split
            blocks_tex.append("\n".join([rf"\begin{{minipage}}[t]{{{width}\textwidth}}", r"\centering", *lines,
                                         r"\end{minipage}"]))
            blocks_md.append(f"({chr(97 + k)}) {name}\n\n" + md_table(["Method"] + mheads, md_rows))
        caption = (r"\small\textbf{" + self.title.replace("%", r"\%") + r".} Success rates (\%) per task; rollouts per cell as "
                   r"logged (paper: 100 per xArm7 task, 20 per YAM task). \textbf{Bold} marks the best per column. "
                   + source_note(rs))
        tex = table_env(self.label, caption, "%\n\\hfill\n".join(blocks_tex))
        md = f"**{self.title}.** {source_note(rs)}\n\n" + "\n\n".join(blocks_md)
        return Rendered(self.name, tex, md + "\n", values)
