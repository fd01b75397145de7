"""What every table module shares: the number format of the paper, best-value marks, booktabs
LaTeX and a Markdown twin, and the column labels (a stand-in is always labelled as one)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import ClassVar

from harness.results import ResultSet

# The paper's column names for the systems it reports. Our runs never borrow these: a method of
# ours is shown under its own label, with "(stand-in)" where it imitates one of these systems.
PAPER_LABELS: dict[str, tuple[str, str]] = {  # key: (LaTeX, Markdown)
    "gr00t-n1.7": ("GR00T~N1.7", "GR00T N1.7"),
    "gr00t-n1.5": ("GR00T~N1.5", "GR00T N1.5"),
    "pi0.5": (r"$\pi_{0.5}$", "π0.5"),
    "pi0": (r"$\pi_0$", "π0"),
    "vpp": ("VPP", "VPP"),
    "cosmos-policy": ("Cosmos~Policy", "Cosmos Policy"),
    "pointaction": (r"\textbf{PointAction (Ours)}", "**PointAction (Ours)**"),
    "tesseract": ("TesserAct", "TesserAct"),
    "4dnex": ("4DNeX", "4DNeX"),
    "lvp": ("LVP", "LVP"),
    "wan2.1-14b": ("Wan 2.1 14B", "Wan 2.1 14B"),
    "pointaction+streamvggt": ("Ours* (w. StreamVGGT)", "Ours* (w. StreamVGGT)"),
    "megasam-on-ours": ("MegaSAM (on our RGB)", "MegaSAM (on our RGB)"),
    "da3-on-ours": ("DepthAnything-V3 (on our RGB)", "DepthAnything-V3 (on our RGB)"),
}


def tex_escape(s: str) -> str:
    return (s.replace("\\", r"\textbackslash{}").replace("&", r"\&").replace("%", r"\%")
            .replace("_", r"\_").replace("#", r"\#"))


# LaTeX -> Markdown for the strings a table writes in both: the Markdown twin is rendered from the
# LaTeX text, so the two cannot say different things, and no macro reaches a .md file.
_MATH_SYMBOLS = {"pi": "π", "alpha": "α", "beta": "β", "gamma": "γ", "delta": "δ", "epsilon": "ε",
                 "mu": "μ", "sigma": "σ", "lambda": "λ", "tau": "τ", "times": "×", "cdot": "·",
                 "mid": "∣", "uparrow": "↑", "downarrow": "↓", "pm": "±", "leq": "≤", "geq": "≥",
                 "approx": "≈", "rightarrow": "→", "to": "→"}
_SUPERSCRIPT = str.maketrans("0123456789-+", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻⁺")
_TEXT_MACROS = {"textbackslash": "∖", "ldots": "…", "dots": "…"}  # ∖: a .md file holds no backslash
_ESCAPED = "&%_#${}"  # \% and the like: the character itself, set aside while macros are read


def _math_to_md(m: str) -> str:
    m = re.sub(r"\\([A-Za-z]+)", lambda x: _MATH_SYMBOLS.get(x.group(1), x.group(1)), m)
    m = re.sub(r"\^\{([^{}]*)\}", lambda x: x.group(1).translate(_SUPERSCRIPT), m)
    m = re.sub(r"\^(.)", lambda x: x.group(1).translate(_SUPERSCRIPT), m)
    m = re.sub(r"_\{([^{}]*)\}", r"\1", m)
    m = re.sub(r"_(.)", r"\1", m)
    m = m.replace("\\,", " ").replace("\\;", " ").replace("\\!", "").replace("{", "").replace("}", "")
    return re.sub(r" {2,}", " ", m).strip()


def md_text(tex: str) -> str:
    """A LaTeX fragment of a table (labels, cells, captions) as Markdown: \\textbf{x} -> **x**,
    \\emph/\\textit -> *x*, math to Unicode ($\\pi_0$ -> π0, $1 \\times 10^{-4}$ -> 1 × 10⁻⁴), \\% -> %,
    ~ -> space, --- -> —, -- -> –; other macros keep only their argument, or vanish when they take
    none. No backslash is left."""
    held = {c: chr(0xE000 + i) for i, c in enumerate(_ESCAPED)}  # private-use placeholders
    s = re.sub(r"\\([&%_#${}])", lambda x: held[x.group(1)], tex)
    s = re.sub(r"\\phantom\{[^{}]*\}", "", s)
    s = re.sub(r"\\(" + "|".join(_TEXT_MACROS) + r")(?:\{\})?", lambda x: _TEXT_MACROS[x.group(1)], s)
    s = re.sub(r"\$([^$]*)\$", lambda x: _math_to_md(x.group(1)), s)
    for _ in range(4):  # nested formatting, innermost first
        s2 = re.sub(r"\\textbf\{([^{}]*)\}", r"**\1**", s)
        s2 = re.sub(r"\\(?:emph|textit)\{([^{}]*)\}", r"*\1*", s2)
        s2 = re.sub(r"\\[A-Za-z]+\{([^{}]*)\}", r"\1", s2)
        if s2 == s:
            break
        s = s2
    # what is left: argument-less macros (\\small, \\centering): a symbol where one is known, else nothing
    s = re.sub(r"\\([A-Za-z]+)(?:\{\})?( ?)", lambda x: _MATH_SYMBOLS[x.group(1)] + x.group(2)
               if x.group(1) in _MATH_SYMBOLS else "", s)
    s = s.replace("\\,", " ").replace("\\ ", " ").replace("~", " ")
    s = s.replace("---", "—").replace("--", "–")
    for c, h in held.items():
        s = s.replace(h, c)
    return re.sub(r" {2,}", " ", s)


def column_label(rs: ResultSet, method: str, label: str | None = None) -> tuple[str, str]:
    """(LaTeX, Markdown) heading for a method column."""
    if rs.kind == "paper":
        return PAPER_LABELS.get(method, (tex_escape(method), method))
    text = marked_label(method, label or method)
    return tex_escape(text), text


def marked_label(method: str, label: str) -> str:
    """`label`, with "(stand-in)" added where `method` stands in for a system whose weights are not here."""
    if _stand_in_for(method) and "stand-in" not in label.lower():
        return f"{label} (stand-in)"
    return label


def _stand_in_for(method: str) -> str | None:
    from harness.catalog import METHODS

    if method not in METHODS:
        return None
    try:
        return METHODS.get(method).stand_in_for
    except Exception:  # an unimportable plugin still gets a column, just without the mark
        return None


@dataclass
class Num:
    """One displayed number. None renders as the missing mark."""

    value: float | None
    digits: int = 1
    bold: bool = False
    pad: bool = True  # \phantom{0} before a single-digit value, so columns align as in the paper
    interval: tuple[float, float] | None = None  # a 95 % interval in the value's units, shown after it
    spread: float | None = None  # a standard deviation over episodes, shown after it as "± s"

    def text(self) -> str:
        return "-" if self.value is None else f"{self.value:.{self.digits}f}"

    def _interval(self) -> str:
        if self.interval is None or self.value is None:
            return ""
        lo, hi = self.interval
        return f"[{lo:.{self.digits}f}, {hi:.{self.digits}f}]"

    def shown(self) -> float | None:
        return None if self.value is None else round(self.value, self.digits)

    def latex(self) -> str:
        if self.value is None:
            return "-"
        s = self.text()
        if self.pad and abs(self.value) < 10 and not s.startswith("-"):
            s = r"\phantom{0}" + s
        s = rf"\textbf{{{s}}}" if self.bold else s
        s += rf"\,{{\scriptsize{self._interval()}}}" if self.interval is not None else ""
        return s + (rf"\,{{\scriptsize$\pm${self.spread:.{self.digits}f}}}" if self.spread is not None else "")

    def md(self) -> str:
        s = f"**{self.text()}**" if self.bold and self.value is not None else self.text()
        s += f" {self._interval()}" if self.interval is not None and self.value is not None else ""
        return s + (f" ± {self.spread:.{self.digits}f}" if self.spread is not None and self.value is not None else "")


def mark_best(nums: list[Num], higher_is_better: bool = True) -> None:
    """Bold the best displayed value(s); ties (equal after rounding) are all bold."""
    shown = [n.shown() for n in nums if n.value is not None]
    if not shown:
        return
    best = max(shown) if higher_is_better else min(shown)
    for n in nums:
        n.bold = n.value is not None and n.shown() == best


@dataclass
class Rendered:
    name: str
    latex: str
    markdown: str
    # key (row, column[, regime]) -> (value as shown, bold?): what audits and tests read
    values: dict[tuple, tuple] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


@dataclass
class Skipped:
    name: str
    reason: str


def booktabs(colspec: str, header: list[str], body: list[list[str] | str]) -> str:
    """A tabular: header row, \\midrule, body rows (a str item is emitted as is, e.g. a rule)."""
    lines = [rf"\begin{{tabular}}{{{colspec}}}", r"\toprule", " & ".join(header) + r" \\", r"\midrule"]
    for row in body:
        lines.append(row if isinstance(row, str) else " & ".join(row) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines)


def table_env(label: str, caption: str, inner: str) -> str:
    return "\n".join([r"\begin{table}[t]", r"\centering", rf"\caption{{{caption}}}", rf"\label{{{label}}}",
                      inner, r"\end{table}", ""])


def md_table(header: list[str], body: list[list[str]]) -> str:
    """A pipe table. A "|" inside a cell is written &#124; (not \\|: a .md file holds no backslash)."""
    def row(cells: list[str]) -> str:
        return "| " + " | ".join(c.replace("|", "&#124;") for c in cells) + " |"

    lines = [row(header), "|" + "|".join("---" for _ in header) + "|"]
    lines += [row(r) for r in body]
    return "\n".join(lines)


def source_note(rs: ResultSet) -> str:
    if rs.kind == "paper":
        return "Numbers as published in the paper (results/paper)."
    runs = ", ".join(sorted({m.get("run_id", "?") for m in rs.manifests}))
    tasks = {t for m in rs.manifests for t in m.get("tasks", [])}
    on = ""
    if tasks and not any(t.startswith("robocasa/") for t in tasks):
        from harness.catalog import TASK_GROUPS

        on = (" on sim15 tasks (ManiSkill3 and robosuite, in the roles of RoboCasa365's; not RoboCasa365)"
              if tasks <= set(TASK_GROUPS["sim15"]) else
              " on simulated tasks (ManiSkill3 and robosuite; not RoboCasa365, not the paper's real robots)")
    if any(m.get("source") == "operator trials" for m in rs.manifests):  # `harness ingest-trials`
        on += (" and" if on else "") + " from real-robot trials an operator logged"
    return f"Numbers from this harness's runs ({runs}){on}; not the paper's."


class Table:
    name: ClassVar[str]
    label: ClassVar[str]
    title: ClassVar[str]

    def build(self, rs: ResultSet) -> Rendered | Skipped:
        raise NotImplementedError
