"""`harness audit`: the paper's prose claims that restate table numbers, recomputed from the tables.

The claims live in harness/tables/claims.yaml; this module only evaluates them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from harness.core.errors import ConfigError
from harness.results import ResultSet
from harness.tables.base import Rendered
from harness.tables.generate import build_all

CLAIMS = Path(__file__).parent / "tables" / "claims.yaml"


@dataclass(frozen=True)
class Verdict:
    id: str
    where: str
    text: str
    claimed: Any
    computed: Any
    consistent: bool | None  # None: the tables lack a number the claim needs
    detail: str = ""


def _decimals(x: float) -> int:
    s = f"{x}"
    return len(s.split(".")[1]) if "." in s else 0


def _tol(claim: dict, claimed: float) -> float:
    return float(claim["tol"]) if "tol" in claim else 0.5 * 10 ** -_decimals(claimed) + 1e-9


class _Lookup:
    def __init__(self, tables: dict[str, Rendered], cid: str) -> None:
        self.tables, self.cid = tables, cid

    def __call__(self, ref: list) -> float:
        name, *key = ref
        if name not in self.tables:
            raise KeyError(f"table {name!r} was not rendered")
        vals = self.tables[name].values
        k = tuple(key)
        if k not in vals:
            raise KeyError(f"{name} has no cell {k}")
        return vals[k][0]

    def bold(self, ref: list) -> bool:
        name, *key = ref
        return self.tables[name].values[tuple(key)][1]


def evaluate(claim: dict, tables: dict[str, Rendered]) -> Verdict:
    cid = claim.get("id", "?")
    for field in ("id", "op", "claimed", "text"):
        if field not in claim:
            raise ConfigError(f"{CLAIMS}: claim {cid!r} has no '{field}'")
    get = _Lookup(tables, cid)
    op, claimed = claim["op"], claim["claimed"]
    base = dict(id=cid, where=claim.get("where", ""), text=claim["text"], claimed=claimed)
    try:
        if op == "value":
            v = get(claim["ref"])
            return Verdict(**base, computed=v, consistent=abs(v - claimed) <= _tol(claim, claimed))
        if op == "diff":
            v = round(get(claim["a"]) - get(claim["b"]), 6)
            return Verdict(**base, computed=v, consistent=abs(v - claimed) <= _tol(claim, claimed))
        if op == "ratio_range":
            a = get(claim["a"])
            ratios = [round(a / get(b), 3) for b in claim["bs"]]
            lo, hi = claimed
            tol = _tol(claim, lo)
            return Verdict(**base, computed=ratios, consistent=all(lo - tol <= r <= hi + tol for r in ratios))
        if op == "bold_all":
            t = tables[claim["table"]]
            cells = {k: b for k, (_, b) in t.values.items() if claim["method"] in k}
            if not cells:
                raise KeyError(f"{claim['table']} has no cells of {claim['method']!r}")
            not_best = sorted(str(k) for k, b in cells.items() if not b)
            return Verdict(**base, computed=not not_best,
                           consistent=(not not_best) == bool(claimed),
                           detail=("not best in: " + "; ".join(not_best)) if not_best else f"best in all {len(cells)} cells")
        if op == "is_min":
            v = get(claim["ref"])
            others = [get(r) for r in claim["refs"]]
            is_min = v <= min(others)
            return Verdict(**base, computed=is_min, consistent=is_min == bool(claimed),
                           detail=f"{v} against min {min(others)}")
        if op == "granularity":
            v, n = get(claim["ref"]), int(claim["n"])
            k = v / 100 * n
            whole = math.isclose(k, round(k), abs_tol=1e-6)
            return Verdict(**base, computed=whole, consistent=whole == bool(claimed),
                           detail=f"{v}% of {n} rollouts = {k:g} successes")
    except KeyError as e:
        return Verdict(**base, computed=None, consistent=None, detail=f"cannot check: {e}")
    raise ConfigError(f"{CLAIMS}: claim {cid!r} has unknown op {op!r}")


def load_claims(path: Path = CLAIMS) -> list[dict]:
    claims = yaml.safe_load(Path(path).read_text())
    if not isinstance(claims, list):
        raise ConfigError(f"{path}: expected a list of claims")
    ids = [c.get("id") for c in claims]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ConfigError(f"{path}: repeated claim ids {dup}")
    return claims


def audit(rs: ResultSet, path: Path = CLAIMS) -> list[Verdict]:
    tables = {t.name: t for t in build_all(rs) if isinstance(t, Rendered)}
    return [evaluate(c, tables) for c in load_claims(path)]


def format_verdicts(verdicts: list[Verdict]) -> str:
    lines = []
    for v in verdicts:
        mark = {True: "consistent  ", False: "INCONSISTENT", None: "unchecked   "}[v.consistent]
        comp = v.computed if not isinstance(v.computed, float) else f"{v.computed:g}"
        lines.append(f"[{mark}] {v.id}: claimed {v.claimed}, computed {comp}"
                     + (f" ({v.detail})" if v.detail else "") + f"\n    {v.where}: \"{v.text}\"")
    bad = sum(v.consistent is False for v in verdicts)
    unk = sum(v.consistent is None for v in verdicts)
    lines.append(f"{len(verdicts)} claims: {len(verdicts) - bad - unk} consistent, {bad} inconsistent"
                 + (f", {unk} could not be checked" if unk else ""))
    return "\n".join(lines)
