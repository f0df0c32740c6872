"""Server-side SVG charts (no JavaScript, no library from the internet): the histogram of choices
(the paper's Fig. 5). Styling is through classes defined in static/css/admin.css, because the CSP
forbids inline styles; SVG presentation attributes (fill, x, y) are not styles and are allowed."""

from __future__ import annotations

from collections.abc import Sequence
from html import escape

WIDTH = 420
HEIGHT = 220
PAD_L, PAD_R, PAD_T, PAD_B = 36, 10, 14, 34


def histogram_svg(
    counts: Sequence[int], *, title: str, label_base: int = 0, highlight: Sequence[int] = ()
) -> str:
    """Bars of the number of participants per level; modes in `highlight` get their own class."""
    n_levels = len(counts)
    if n_levels == 0:
        raise ValueError("counts must not be empty")
    top = max(max(counts), 1)
    plot_w = WIDTH - PAD_L - PAD_R
    plot_h = HEIGHT - PAD_T - PAD_B
    bar_w = plot_w / n_levels
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="histogram" viewBox="0 0 {WIDTH} {HEIGHT}"'
        f' role="img" aria-label="{escape(title)}">',
        f"<title>{escape(title)}</title>",
        f'<line class="axis" x1="{PAD_L}" y1="{PAD_T + plot_h}" x2="{WIDTH - PAD_R}"'
        f' y2="{PAD_T + plot_h}"/>',
        f'<line class="axis" x1="{PAD_L}" y1="{PAD_T}" x2="{PAD_L}" y2="{PAD_T + plot_h}"/>',
    ]
    step = max(1, round(top / 5))
    for tick in range(0, top + 1, step):
        y = PAD_T + plot_h - plot_h * tick / top
        parts.append(
            f'<text class="tick" x="{PAD_L - 4}" y="{y + 4:.1f}" text-anchor="end">{tick}</text>'
        )
    hl = set(highlight)
    for k, n in enumerate(counts):
        h = plot_h * n / top
        x = PAD_L + k * bar_w + bar_w * 0.1
        y = PAD_T + plot_h - h
        cls = "bar mode" if k in hl else "bar"
        parts.append(
            f'<rect class="{cls}" x="{x:.1f}" y="{y:.1f}" width="{bar_w * 0.8:.1f}"'
            f' height="{h:.1f}"><title>level {k + label_base}: {n}</title></rect>'
        )
        parts.append(
            f'<text class="tick" x="{x + bar_w * 0.4:.1f}" y="{PAD_T + plot_h + 14}"'
            f' text-anchor="middle">{k + label_base}</text>'
        )
        if n:
            parts.append(
                f'<text class="count" x="{x + bar_w * 0.4:.1f}" y="{y - 3:.1f}"'
                f' text-anchor="middle">{n}</text>'
            )
    parts.append(
        f'<text class="axis-label" x="{PAD_L + plot_w / 2:.1f}" y="{HEIGHT - 4}"'
        ' text-anchor="middle">level chosen as most natural</text>'
    )
    parts.append("</svg>")
    return "".join(parts)
