"""The table generator against the paper: every number and bold mark of the seven tables."""

import json
import shutil
from pathlib import Path

import pytest

from harness.results import load_source
from harness.tables import PAPER_ORDER, TABLES
from harness.tables.base import Rendered, Skipped
from harness.tables.generate import build_all, write_tables
from latex_rows import body_rows, table_block

ROOT = Path(__file__).resolve().parent.parent
PAPER_TEX = ROOT.parent / "shared" / "paper" / "pointaction.tex"
# The same seven tables copied verbatim, for a checkout without shared/ beside it.
VENDORED = ROOT / "tests" / "data" / "paper_tables.tex"
LABELS = {name: TABLES.get(name).label for name in PAPER_ORDER}


@pytest.fixture(scope="module")
def paper_tex():
    return (PAPER_TEX if PAPER_TEX.is_file() else VENDORED).read_text()


def test_vendored_tables_equal_the_paper():
    if not PAPER_TEX.is_file():
        pytest.skip(f"the paper's LaTeX is not at {PAPER_TEX}")
    paper, vendored = PAPER_TEX.read_text(), VENDORED.read_text()
    for name in PAPER_ORDER:
        assert table_block(paper, LABELS[name]) == table_block(vendored, LABELS[name])


@pytest.fixture(scope="module")
def rendered():
    rs = load_source("paper", paper_dir=ROOT / "results" / "paper")
    return {t.name: t for t in build_all(rs)}


def test_all_seven_tables_render_from_the_paper_set(rendered):
    assert sorted(rendered) == sorted(PAPER_ORDER)
    assert all(isinstance(t, Rendered) for t in rendered.values())


@pytest.mark.parametrize("name", PAPER_ORDER)
def test_every_number_and_bold_mark_equals_the_paper(paper_tex, rendered, name):
    want = body_rows(table_block(paper_tex, LABELS[name]))
    got = body_rows(rendered[name].latex)
    assert len(got) == len(want), f"{name}: {len(got)} rows, the paper has {len(want)}"
    for i, (g, w) in enumerate(zip(got, want)):
        assert g == w, f"{name} row {i + 1}: ours {g}, paper {w}"


def test_averages_are_computed_from_per_task_cells(rendered):
    """VPP, Cosmos Policy and PointAction have only per-task cells in the paper set, so the main
    table's numbers for them (34.5, 45.2, 47.7, ...) are computed, and equal the published ones."""
    rs = load_source("paper", paper_dir=ROOT / "results" / "paper")
    df = rs.cells
    sim = df[(df["metric"] == "success_rate") & df["regime"].isin(["id", "ood-env", "ood-task"])
             & df["variant"].isna()]
    for m in ("vpp", "cosmos-policy", "pointaction"):
        assert not sim[sim["method"] == m]["aggregate"].any()
    v = rendered["simulation"].values
    assert v[("id", "vpp")][0] == 34.5 and v[("ood-env", "cosmos-policy")][0] == 42.9
    assert v[("ood-task", "pointaction")] == (17.0, True)
    assert rendered["per_task"].values[("Seen-task Avg.", "gr00t-n1.5", "id")][0] == 43.6


def all_values(rendered_by_name):
    return {(name, k): v for name, t in rendered_by_name.items() for k, v in t.values.items()}


def test_changing_one_cell_changes_exactly_its_dependents(tmp_path, rendered):
    copy = tmp_path / "paper"
    shutil.copytree(ROOT / "results" / "paper", copy)
    path = copy / "cells.jsonl"
    rows = [json.loads(x) for x in path.read_text().splitlines()]
    hit = [r for r in rows if r["method"] == "pointaction" and r["task"] == "robocasa/OpenDrawer"
           and r["regime"] == "id"]
    assert len(hit) == 1
    hit[0]["value"], hit[0]["successes"] = 0.10, 10
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    after = {t.name: t for t in build_all(load_source("paper", paper_dir=copy))}
    before_v, after_v = all_values(rendered), all_values(after)
    assert before_v.keys() == after_v.keys()
    changed = {k for k in before_v if before_v[k] != after_v[k]}
    # 47.7 -> 41.7 on average: Cosmos Policy (45.2) becomes the best ID result.
    assert changed == {
        ("per_task", ("OpenDrawer", "pointaction", "id")),  # the cell: 70 -> 10, loses bold
        ("per_task", ("OpenDrawer", "cosmos-policy", "id")),  # 57 gains bold
        ("per_task", ("Seen-task Avg.", "pointaction", "id")),  # 47.7 -> 41.7
        ("per_task", ("Seen-task Avg.", "cosmos-policy", "id")),  # 45.2 gains bold
        ("simulation", ("id", "pointaction")),
        ("simulation", ("id", "cosmos-policy")),
    }, changed
    assert after_v[("simulation", ("id", "pointaction"))] == (41.7, False)
    assert after_v[("simulation", ("id", "cosmos-policy"))] == (45.2, True)


def test_committed_paper_tables_do_not_drift(tmp_path):
    """paper_tables/ in git equals what `harness tables` writes now."""
    out = tmp_path / "tables"
    write_tables(["paper"], out, results_dir=ROOT / "results" / "reference",
                 paper_dir=ROOT / "results" / "paper")
    committed = ROOT / "paper_tables" / "paper"
    names = sorted(p.name for p in (out / "paper").iterdir())
    assert names == sorted(p.name for p in committed.iterdir())
    for n in names:
        assert (out / "paper" / n).read_text() == (committed / n).read_text(), f"paper_tables/paper/{n} drifted"


def test_runs_without_table_results_are_skipped_with_a_reason():
    rs = load_source(str(ROOT / "results" / "reference" / "ci" / "smoke"))  # random + expert only
    items = build_all(rs)
    assert all(isinstance(t, Skipped) and t.reason for t in items)
    assert any("simulation" in t.reason for t in items)


# A LaTeX macro (\textbf, \mid, ...), a math span ($\pi_0$), or a LaTeX-only spelling (-- or ~).
LATEX_IN_MD = __import__("re").compile(r"\\|\$[^$]*\$|\\[A-Za-z]+|(?<![-|])--(?![-|])|~")


@pytest.mark.parametrize("source", ["paper", str(ROOT / "results" / "ablation-small")])
def test_markdown_tables_carry_no_latex(tmp_path, source):
    """Every generated .md is Markdown: bold as **...**, π not $\\pi$, no backslash anywhere."""
    out = tmp_path / "tables"
    write_tables([source], out, results_dir=ROOT / "results" / "reference", paper_dir=ROOT / "results" / "paper")
    mds = sorted(out.rglob("*.md"))
    assert mds
    for md in mds:
        for i, line in enumerate(md.read_text().splitlines(), 1):
            if set(line) <= set("|-"):  # the header rule |---|---|
                continue
            assert not LATEX_IN_MD.search(line), f"{md.name}:{i}: {line}"
    if source == "paper":
        per_task = (out / "paper" / "per_task.md").read_text()
        assert "| **Seen-task Avg.** |" in per_task and "**47.7** ∣ **44.1**" in per_task
        assert "β1, β2" in (out / "paper" / "hyperparams.md").read_text()


def test_committed_markdown_tables_carry_no_backslash():
    mds = sorted((ROOT / "paper_tables").rglob("*.md"))
    assert mds and not [p for p in mds if "\\" in p.read_text()]


def test_md_text_converts_the_latex_the_tables_use():
    from harness.tables.base import md_text

    assert md_text(r"\textbf{Seen-task Avg.}") == "**Seen-task Avg.**"
    assert md_text(r"$\pi_{0.5}$") == "π0.5" and md_text(r"$\pi_0$") == "π0"
    assert md_text(r"50\% of GR00T~N1.5") == "50% of GR00T N1.5"
    assert md_text(r"XYZ Only -- Full Scene --- x") == "XYZ Only – Full Scene — x"
    assert md_text(r"$1 \times 10^{-4}$") == "1 × 10⁻⁴"
    assert md_text(r"\textbf{\phantom{0}5.0} $\mid$ 4") == "**5.0** ∣ 4"
    assert "\\" not in md_text(r"a\textbackslash{}b \small c \_d")


def test_replay_floors_are_each_methods_own():
    """A floor is scored over as many rows as the method's first chunk, so PointAction (a 49-frame chunk)
    and the VLA stand-ins (short chunks) have different floors; the table shows each group's, not the
    first column's for all (results/reference/ci/real-replay holds both kinds)."""
    from harness.store import read_jsonl

    ref = Path(__file__).resolve().parent.parent / "results" / "reference" / "ci" / "real-replay"
    out = TABLES.get("replay")().build(load_source(str(ref)))
    assert isinstance(out, Rendered), out
    recs = [r for r in read_jsonl(ref / "episodes.jsonl") if r["regime"] == "replay" and r.get("metrics")]
    hold = {}
    for r in recs:
        hold.setdefault(r["label"], []).append(r["metrics"]["action_error_hold"])
    mean = {k: sum(v) / len(v) for k, v in hold.items()}
    assert abs(mean["PointAction"] - mean["pi-like"]) > 0.01, mean  # the premise: the floors differ
    floor_rows = {m: v for (_, m, metric), v in out.values.items() if m.startswith("Holding still")
                  and metric == "action_error"}
    named = [m for m in floor_rows if "PointAction" in m]
    assert named and all("pi-like" not in m for m in named), floor_rows
    assert any("pi-like" in m for m in floor_rows), floor_rows
