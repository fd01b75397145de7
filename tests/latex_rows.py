"""Reading the numbers (and which are bold) out of a LaTeX table, row by row, for comparisons."""

from __future__ import annotations

import re

NUM = re.compile(r"-?\d+(?:\.\d+)?")


def table_block(tex: str, label: str) -> str:
    i = tex.index(rf"\label{{{label}}}")
    start = tex.rindex(r"\begin{table}", 0, i)
    end = tex.index(r"\end{table}", i)
    return tex[start:end]


def _strip_comments(s: str) -> str:
    return re.sub(r"(?<!\\)%.*", "", s)


def _bold_spans(s: str) -> list[tuple[int, int]]:
    spans = []
    for m in re.finditer(r"\\textbf\{", s):
        depth, j = 1, m.end()
        while j < len(s) and depth:
            depth += {"{": 1, "}": -1}.get(s[j], 0)
            j += 1
        spans.append((m.end(), j - 1))
    return spans


def cell_numbers(cell: str) -> list[tuple[float, bool]]:
    cell = cell.replace(r"\phantom{0}", "")
    cell = re.sub(r"\\cite\{[^}]*\}", "", cell)
    spans = _bold_spans(cell)
    out = []
    for m in NUM.finditer(cell):
        if m.start() > 0 and cell[m.start() - 1] == "_":  # a subscript such as \delta_1
            continue
        bold = any(a <= m.start() < b for a, b in spans)
        out.append((float(m.group()), bold))
    return out


def body_rows(block: str) -> list[list[tuple[float, bool]]]:
    """Data rows of every tabular in a table block: numbers of all but the first column."""
    block = _strip_comments(block)
    rows = []
    for tab in re.findall(r"\\begin\{tabular\}(.*?)\\end\{tabular\}", block, flags=re.S):
        if r"\midrule" not in tab:
            continue
        body = tab.split(r"\midrule", 1)[1].split(r"\bottomrule", 1)[0]
        for raw in body.split(r"\\"):
            line = re.sub(r"\\(midrule|cmidrule\(lr\)\{[^}]*\}|cmidrule\{[^}]*\})", "", raw).strip()
            if not line or line.startswith(r"\multicolumn"):
                continue
            cells = line.split("&")
            rows.append([x for c in cells[1:] for x in cell_numbers(c)])
    return rows
