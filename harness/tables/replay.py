"""Offline replay table (our runs only; the paper has none): per unseen arm, each method's first-chunk
errors on recorded held-out episodes (the real-replay suite's `replay` regime, harness/replay.py), with
the floors of holding still and of the demos' mean played blind as rows."""

from __future__ import annotations

from harness.results import ResultSet
from harness.tables.base import Num, Rendered, Skipped, Table, column_label, mark_best, md_table, source_note, \
    table_env
from harness.tables.query import columns, of_column, select
from harness.tables.realworld import ARM_NAMES, SUITES, arm_task

METRICS = ("action_error", "path_error")
HEAD = {"action_error": "action error (m)", "path_error": "path error (m)"}
FLOORS = (("hold", "Holding still (floor)"), ("blind", "Demos' mean, blind (floor)"))


class ReplayTable(Table):
    name = "replay"
    label = "tab:replay_offline"
    title = "Offline replay on recorded held-out episodes of arms unseen in pretraining"

    def build(self, rs: ResultSet) -> Rendered | Skipped:
        if rs.kind == "paper":
            return Skipped(self.name, "the paper publishes no offline replay numbers (our runs only)")
        keys = [*METRICS, *(f"{m}_{f}" for m in METRICS for f, _ in FLOORS)]
        df = select(rs, keys, SUITES, ("replay",))
        if not len(df):
            return Skipped(self.name, "needs action_error / path_error cells in regime `replay` from a `real-replay` run")
        df = df.assign(arm=[arm_task(t).split("/", 1)[0] for t in df["task"]])
        tex_rows, md_rows, values = [], [], {}
        for arm in dict.fromkeys(df["arm"]):
            d = df[df["arm"] == arm]
            cols = columns(d, variant=False)
            rows = [(column_label(rs, c.method, c.label), [_mean(of_column(d, c), m) for m in METRICS]) for c in cols]
            rows += _floor_rows(d, cols)
            nums = [[Num(v, 3, pad=False) for v in vals] for _, vals in rows]
            for j in range(len(METRICS)):
                mark_best([r[j] for r in nums], higher_is_better=False)
            name = ARM_NAMES.get(arm, arm)
            tex_rows.append(rf"\multicolumn{{3}}{{l}}{{\textit{{{name}}}}} \\")
            md_rows.append([f"*{name}*", "", ""])
            for ((lab, mlab), _), row in zip(rows, nums):
                tex_rows.append(" & ".join([lab] + [n.latex() for n in row]) + r" \\")
                md_rows.append([mlab] + [n.md() for n in row])
                for m, n in zip(METRICS, row):
                    values[(name, mlab, m)] = (n.shown(), n.bold)
        caption = (r"\small\textbf{" + self.title + r".} Each method's first chunk from the recording's first frame, "
                   r"against the recording's end-effector targets: action error time-aligned, path error the mean "
                   r"nearest-point distance between the two paths (metres, means over episodes). \textbf{Bold}: "
                   "lowest per arm and column. " + source_note(rs))
        body = "\n".join([r"\begin{tabular}{lcc}", r"\toprule",
                          r"Method & Action error (m) $\downarrow$ & Path error (m) $\downarrow$ \\", r"\midrule",
                          *tex_rows, r"\bottomrule", r"\end{tabular}"])
        md = (f"**{self.title}.** {source_note(rs)}\n\n"
              + md_table(["Method", HEAD["action_error"], HEAD["path_error"]], md_rows))
        return Rendered(self.name, table_env(self.label, caption, body), md + "\n", values)


def _floor_rows(d, cols) -> list[tuple[tuple[str, str], list]]:
    """The floors' rows. A floor is scored over as many rows as the method's own first chunk (a longer
    chunk has further to go), so methods with chunks of different lengths have different floors: one set
    of rows per group of methods whose floors agree, naming the methods when there is more than one."""
    groups: dict[tuple, list] = {}
    for c in cols:
        vals = tuple(_mean(of_column(d, c), f"{m}_{f}") for f, _ in FLOORS for m in METRICS)
        if any(v is not None for v in vals):
            groups.setdefault(tuple(None if v is None else round(v, 3) for v in vals), []).append((c, vals))
    rows = []
    for members in groups.values():
        vals = members[0][1]
        names = ", ".join(c.label for c, _ in members)
        for i, (_, what) in enumerate(FLOORS):
            lab = what if len(groups) == 1 else f"{what[:-1]}; {names})"
            rows.append(((lab, lab), list(vals[i * len(METRICS):(i + 1) * len(METRICS)])))
    return rows


def _mean(d, metric: str) -> float | None:
    v = d[d["metric"] == metric]
    if not len(v):
        return None
    n = v["n"].astype(float)
    return float((v["value"].astype(float) * n).sum() / n.sum())
