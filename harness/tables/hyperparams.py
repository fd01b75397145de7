"""Hyperparameters of the RGB-XYZ video model."""

from __future__ import annotations

import math

from harness.results import ResultSet
from harness.tables.base import Rendered, Skipped, Table, booktabs, md_table, md_text, source_note, table_env

ROWS = [("hparam/optimizer", "Optimizer"), ("hparam/lr", "Learning Rate"),
        ("hparam/weight_decay", "Weight Decay"), ("hparam/betas", r"$\beta_1, \beta_2$"),
        ("hparam/batch_size", "Global Batch Size"), None,
        ("hparam/lora", r"LoRA Rank / $\alpha$ / Dropout"),
        ("hparam/xyz_latent_norm", r"XYZ Latent Norm ($\mu, \sigma$)")]


def sci(x: float) -> str:
    """1e-4 -> $1 \\times 10^{-4}$ (the paper's style for rates)."""
    exp = int(math.floor(math.log10(abs(x))))
    mant = x / 10 ** exp
    m = f"{mant:.2f}".rstrip("0").rstrip(".")
    return rf"${m} \times 10^{{{exp}}}$"


def fmt(metric: str, v) -> str:
    if isinstance(v, str):
        return v
    if metric == "hparam/betas":
        return "$" + ", ".join(str(x) for x in v) + "$"
    if metric == "hparam/lora":
        return " / ".join(f"${x}$" for x in v)
    if metric == "hparam/xyz_latent_norm":
        return "(" + ", ".join(f"${x}$" for x in v) + ")"
    if isinstance(v, float) and v < 1e-2:
        return sci(v)
    if isinstance(v, float) and v < 1 and metric in ("hparam/lr", "hparam/weight_decay"):
        return sci(v)
    return f"${v}$"


class HyperparamsTable(Table):
    name = "hyperparams"
    label = "tab:hyperparams"
    title = "Hyperparameters for the RGB-XYZ Model"

    def build(self, rs: ResultSet) -> Rendered | Skipped:
        df = rs.cells
        d = df[df["metric"].str.startswith("hparam/") & (df["method"] == "pointaction")] if len(df) else df
        if not len(d):
            return Skipped(self.name, "needs hparam/* cells of `pointaction` (the paper set has them; runs get "
                           "them once a PointAction training run logs its config)")
        got = {r.metric: r.value for r in d.itertuples()}
        body, md = [], []
        for item in ROWS:
            if item is None:
                body.append(r"\midrule")
                continue
            metric, lab = item
            if metric not in got:
                continue
            val = fmt(metric, got[metric])
            body.append([lab, val])
            md.append([md_text(lab), md_text(val)])
        caption = r"\textbf{" + self.title + ".} " + source_note(rs)
        tex = table_env(self.label, caption, booktabs("lc", ["Hyperparameter", "Value"], body))
        mdt = f"**{self.title}.** {source_note(rs)}\n\n" + md_table(["Hyperparameter", "Value"], md)
        return Rendered(self.name, tex, mdt + "\n", {(m, "value"): (v, False) for m, v in got.items()})
