"""The pictures of `harness report`, drawn here without any plotting or JS library: grouped bar charts with
interval whiskers and end-effector paths as inline SVG, frames as PNG data: URIs (zlib, no imaging library).

Every string that reaches the markup goes through `esc` (html.escape): labels, tasks and regimes come from a
run's files, which are untrusted input."""

from __future__ import annotations

import base64
import html
import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np

# tab10: distinguishable, and the same label keeps its colour in every chart of a page
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
           "#17becf")


def esc(x) -> str:
    return html.escape("" if x is None else str(x), quote=True)


def colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


# --- PNG -------------------------------------------------------------------------------------------------


def png_bytes(img: np.ndarray) -> bytes:
    """An (H, W, 3) or (H, W) uint8 array as PNG (8-bit RGB or grey, no filter)."""
    a = np.ascontiguousarray(img)
    if a.dtype != np.uint8 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3) or 0 in a.shape[:2]:
        raise ValueError(f"png_bytes needs a non-empty (H, W, 3) or (H, W) uint8 image; got {a.shape} {a.dtype}")
    h, w = a.shape[:2]
    colour_type = 2 if a.ndim == 3 else 0
    raw = b"".join(b"\x00" + a[y].tobytes() for y in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def png_data_uri(img: np.ndarray) -> str:
    return "data:image/png;base64," + base64.b64encode(png_bytes(img)).decode("ascii")


def img_tag(img: np.ndarray, alt: str, scale_to: int = 96, cls: str = "frame") -> str:
    """An <img> of the frame, shown at least `scale_to` pixels wide (small frames are scaled up, pixelated)."""
    h, w = img.shape[:2]
    width = max(scale_to, w)
    height = round(h * width / w)
    return (f'<img class="{cls}" src="{png_data_uri(img)}" width="{width}" height="{height}" alt="{esc(alt)}" '
            f'title="{esc(alt)}">')


# --- bar charts ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Bar:
    series: int  # index into the page's label list (its colour)
    name: str  # the series' label, for the tooltip
    value: float | None  # None: no value in this group (no bar drawn)
    low: float | None = None  # whisker; None: no whisker
    high: float | None = None
    note: str = ""  # extra tooltip text, e.g. "3/10"


@dataclass(frozen=True)
class Group:
    name: str
    bars: list[Bar]
    floor: float | None = None  # a reference value drawn as a dashed line across the group (e.g. a blank floor)
    floor_name: str = ""


def _nice_step(x: float) -> float:
    """The smallest readable tick step (1, 1.5, 2, 2.5, 3, 4, 5, 6 or 8 times a power of ten) at least x."""
    if not math.isfinite(x) or x <= 0:
        return 0.25
    mag = 10 ** math.floor(math.log10(x))
    for m in (1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10):
        if m * mag >= x * (1 - 1e-9):
            return m * mag
    return 10 * mag


def _fmt(v: float, digits: int) -> str:
    return f"{v:.{digits}f}"


def bar_chart(title: str, groups: list[Group], *, y_max: float | None = None, percent: bool = False,
              digits: int = 2, y_label: str = "") -> str:
    """Inline SVG: one cluster of bars per group (a regime, a task), one bar per series, whiskers for the
    interval, a value axis with gridlines. `percent`: values are fractions, shown 0-100 %."""
    bar_w, gap, pad_l, pad_r, pad_t, pad_b, plot_h = 14, 18, 48, 12, 30, 46, 160
    group_w = [max(len(g.bars), 1) * bar_w + gap for g in groups]
    width = pad_l + sum(group_w) + pad_r
    width = int(max(width, 240, 16 + 7.5 * len(title)))
    height = pad_t + plot_h + pad_b
    vals = [v for g in groups for b in g.bars for v in (b.value, b.high) if v is not None and math.isfinite(v)]
    vals += [g.floor for g in groups if g.floor is not None and math.isfinite(g.floor)]
    step = 0.25 if percent else (y_max / 4 if y_max is not None else _nice_step(max(vals, default=1.0) * 1.02 / 4))
    top = 4 * step if step > 0 else 1.0

    def y(v: float) -> float:
        v = min(max(v, 0.0), top)
        return pad_t + plot_h - plot_h * v / top

    out = [f'<svg class="chart" xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'viewBox="0 0 {width} {height}" role="img" aria-label="{esc(title)}">',
           f'<title>{esc(title)}</title>',
           f'<text x="8" y="16" class="ct">{esc(title)}</text>']
    for k in range(5):
        v = top * k / 4
        yy = y(v)
        tick = f"{100 * v:.0f}%" if percent else f"{v:.6g}"
        out.append(f'<line x1="{pad_l}" x2="{width - pad_r}" y1="{yy:.1f}" y2="{yy:.1f}" class="grid"/>'
                   f'<text x="{pad_l - 4}" y="{yy + 3:.1f}" class="tick" text-anchor="end">{esc(tick)}</text>')
    if y_label:
        out.append(f'<text x="10" y="{pad_t + plot_h / 2:.0f}" class="tick" text-anchor="middle" '
                   f'transform="rotate(-90 10 {pad_t + plot_h / 2:.0f})">{esc(y_label)}</text>')
    x = pad_l + gap / 2
    for g, gw in zip(groups, group_w):
        gname = " ".join(g.name.split())
        for j, b in enumerate(g.bars):
            bx = x + j * bar_w
            if b.value is None or not math.isfinite(b.value):
                out.append(f'<text x="{bx + bar_w / 2:.1f}" y="{y(0) - 3:.1f}" class="na" text-anchor="middle">'
                           f'<title>{esc(b.name)}: not produced</title>-</text>')
                continue
            shown = f"{100 * b.value:.1f}%" if percent else _fmt(b.value, digits)
            tip = f"{b.name} — {gname}: {shown}"
            if b.note:
                tip += f" ({b.note})"
            if b.low is not None and b.high is not None:
                lo, hi = (f"{100 * b.low:.1f}", f"{100 * b.high:.1f}") if percent else (_fmt(b.low, digits),
                                                                                      _fmt(b.high, digits))
                tip += f", 95% interval [{lo}, {hi}]"
            y0, y1 = y(0), y(b.value)
            out.append(f'<rect x="{bx + 1:.1f}" y="{min(y1, y0 - 1):.1f}" width="{bar_w - 2}" '
                       f'height="{max(y0 - y1, 1):.1f}" fill="{colour(b.series)}"><title>{esc(tip)}</title></rect>')
            if b.low is not None and b.high is not None:
                cx, ylo, yhi = bx + bar_w / 2, y(b.low), y(b.high)
                out.append(f'<path d="M{cx:.1f} {ylo:.1f}V{yhi:.1f}M{cx - 3:.1f} {ylo:.1f}h6M{cx - 3:.1f} '
                           f'{yhi:.1f}h6" class="ci"/>')
        if g.floor is not None and math.isfinite(g.floor):
            yy = y(g.floor)
            out.append(f'<line x1="{x - 2:.1f}" x2="{x + len(g.bars) * bar_w + 2:.1f}" y1="{yy:.1f}" y2="{yy:.1f}" '
                       f'class="floor"><title>{esc(g.floor_name)} — {esc(gname)}: '
                       f'{esc(_fmt(g.floor, digits))}</title></line>')
        label_x = x + len(g.bars) * bar_w / 2
        lines = g.name.split("\n")[:2]
        room = max(6, int(gw / 5.5))  # characters that fit under the cluster
        spans = "".join(f'<tspan x="{label_x:.1f}" dy="{0 if i == 0 else 12}">{esc(_short(line, room))}</tspan>'
                        for i, line in enumerate(lines))
        out.append(f'<text x="{label_x:.1f}" y="{pad_t + plot_h + 14}" class="gl" text-anchor="middle">'
                   f'<title>{esc(" ".join(lines))}</title>{spans}</text>')
        x += gw
    out.append(f'<line x1="{pad_l}" x2="{width - pad_r}" y1="{y(0):.1f}" y2="{y(0):.1f}" class="axis"/>')
    out.append("</svg>")
    return "".join(out)


def _short(s: str, n: int) -> str:
    return s if len(s) <= n else s[: max(n - 1, 1)] + "…"


def legend(names: list[str]) -> str:
    """The series' colours, as an HTML list of SVG swatches (in the order of `names`)."""
    items = [f'<li><svg class="swatch" xmlns="http://www.w3.org/2000/svg" width="12" height="12" '
             f'viewBox="0 0 12 12"><rect width="12" height="12" fill="{colour(i)}"/></svg> {esc(n)}</li>'
             for i, n in enumerate(names)]
    return '<ul class="legend">' + "".join(items) + "</ul>"


# --- end-effector paths ----------------------------------------------------------------------------------


PATH_STYLES = {"executed": ("#222222", ""), "predicted": ("#d62728", "5 3"), "chunk": ("#1f77b4", "2 2")}


def path_plot(paths: dict[str, np.ndarray], title: str, size: int = 180) -> str:
    """Inline SVG: the end-effector paths (top view, x right, y up), equal axes, start marked by a dot."""
    pts = [p[:, :2] for p in paths.values() if p is not None and len(p)]
    allp = np.concatenate(pts) if pts else np.zeros((1, 2))
    allp = allp[np.isfinite(allp).all(axis=1)]
    if not len(allp):
        allp = np.zeros((1, 2))
    lo, hi = allp.min(0), allp.max(0)
    span = float(max(hi[0] - lo[0], hi[1] - lo[1], 1e-3))
    mid = (lo + hi) / 2
    pad = 14
    scale = (size - 2 * pad) / span

    def xy(p) -> tuple[float, float]:
        centre = pad + (size - 2 * pad) / 2
        return centre + (p[0] - mid[0]) * scale, centre - (p[1] - mid[1]) * scale

    out = [f'<svg class="paths" xmlns="http://www.w3.org/2000/svg" width="{size}" height="{size + 28}" '
           f'viewBox="0 0 {size} {size + 28}" role="img" aria-label="{esc(title)}"><title>{esc(title)}</title>',
           f'<rect x="0.5" y="0.5" width="{size - 1}" height="{size - 1}" class="frame-box"/>']
    for name, p in paths.items():
        if p is None or not len(p):
            continue
        p = p[np.isfinite(p[:, :2]).all(axis=1)]
        if not len(p):
            continue
        stroke, dash = PATH_STYLES.get(name, ("#555555", ""))
        d = " ".join(f"{a:.1f},{b:.1f}" for a, b in map(xy, p))
        dash_attr = f' stroke-dasharray="{dash}"' if dash else ""
        out.append(f'<polyline points="{d}" fill="none" stroke="{stroke}" stroke-width="1.6"{dash_attr}>'
                   f'<title>{esc(name)} end-effector path ({len(p)} points)</title></polyline>')
        sx, sy = xy(p[0])
        out.append(f'<circle cx="{sx:.1f}" cy="{sy:.1f}" r="2.5" fill="{stroke}"/>')
    shown = ", ".join(n for n, p in paths.items() if p is not None and len(p))
    out.append(f'<text x="4" y="{size + 12}" class="tick">top view, {span:.3f} m across</text>'
               f'<text x="4" y="{size + 24}" class="tick">{esc(shown)}</text></svg>')
    return "".join(out)
