"""Server-side SVG charts (no JavaScript, no library from the internet): the histogram of choices
(the paper's Fig. 5) and a set's survival curve from its stability search. The histogram is styled
through classes defined in static/css/admin.css, the survival curve through SVG presentation
attributes (fill, stroke, x, y), because the CSP forbids inline styles and those are not styles."""

from __future__ import annotations

import math
from collections.abc import Sequence
from html import escape
from typing import Any

import numpy as np
from pydantic import ValidationError

from app.models import StimulusSet
from simulation.core.manifest import ScalingInfo, StabilityInfo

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


SURV_W = 480
SURV_H = 260
# Room above the plot for the second (% of nominal) axis.
S_PAD_L, S_PAD_R, S_PAD_T, S_PAD_B = 44, 14, 40, 40


def report_histograms(rep: dict[str, Any], label_base: int = 0) -> dict[str, str]:
    """The results page's charts: row key -> histogram, for each condition of an experiment
    report (report.experiment_report) and its pooled row, those with at least one choice."""
    pooled = rep["pooled"]
    rows = rep["conditions"] + ([pooled] if pooled and "counts" in pooled else [])
    return {
        row["key"]: histogram_svg(
            row["counts"],
            title=f"Choices: {row['label']}",
            label_base=label_base,
            highlight=row["modes"],
        )
        for row in rows
        if sum(row["counts"])
    }


def _nice_ticks(top: float, n: int = 5) -> list[float]:
    """Round tick values from 0 to `top` (about n of them)."""
    if not top > 0:
        return [0.0]
    raw = top / n
    magnitude = 10.0 ** math.floor(math.log10(raw))
    step = next(m * magnitude for m in (1, 2, 2.5, 5, 10) if m * magnitude >= raw)
    count = int(math.floor(top / step + 1e-9))
    return [k * step for k in range(count + 1)]


def survival_svg(
    amplitudes_rad: Sequence[float],
    survivors: Sequence[int],
    *,
    n_seeds: int,
    nominal_p2p_rad: float,
    criterion_fraction: float | None,
    limit_rad: float | None,
    limit_above_grid: bool = False,
    maximum_rad: float | None = None,
    title: str,
) -> str:
    """The stability search's survival curve: the fraction of `n_seeds` that survived at each
    amplitude (rad p2p on the reference DOF, bottom axis; % of `nominal_p2p_rad`, top axis), the
    criterion as a dashed horizontal line, the limit (and the set's maximum) as vertical lines.
    Colours are SVG presentation attributes, since the CSP forbids inline styles."""
    if len(amplitudes_rad) != len(survivors):
        raise ValueError(
            f"survivors has {len(survivors)} entries but amplitudes_rad has {len(amplitudes_rad)}")
    if not amplitudes_rad:
        raise ValueError("amplitudes_rad must not be empty")
    if n_seeds < 1:
        raise ValueError("n_seeds must be at least 1")
    if not nominal_p2p_rad > 0:
        raise ValueError("nominal_p2p_rad must be > 0")
    if any(n < 0 or n > n_seeds for n in survivors):
        raise ValueError(f"survivors must lie in 0..n_seeds ({n_seeds})")
    marks = [a for a in (limit_rad, maximum_rad) if a is not None]
    top_rad = max([*amplitudes_rad, *marks])
    top_rad = top_rad if top_rad > 0 else 1.0
    plot_w = SURV_W - S_PAD_L - S_PAD_R
    plot_h = SURV_H - S_PAD_T - S_PAD_B
    x0, y0 = S_PAD_L, S_PAD_T + plot_h

    def x_of(rad: float) -> float:
        return x0 + plot_w * rad / top_rad

    def y_of(fraction: float) -> float:
        return y0 - plot_h * fraction

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="survival" viewBox="0 0 {SURV_W} {SURV_H}"'
        f' role="img" aria-label="{escape(title)}">',
        f"<title>{escape(title)}</title>",
        f'<line class="axis" x1="{x0}" y1="{y0}" x2="{x0 + plot_w}" y2="{y0}" stroke="#444"/>',
        f'<line class="axis" x1="{x0}" y1="{S_PAD_T}" x2="{x0 + plot_w}" y2="{S_PAD_T}"'
        ' stroke="#444"/>',
        f'<line class="axis" x1="{x0}" y1="{S_PAD_T}" x2="{x0}" y2="{y0}" stroke="#444"/>',
    ]
    for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
        parts.append(
            f'<text class="tick" x="{x0 - 4}" y="{y_of(frac) + 4:.1f}" text-anchor="end"'
            f' font-size="10" fill="#333">{frac:g}</text>'
        )
    for rad in _nice_ticks(top_rad):
        parts.append(
            f'<text class="tick" x="{x_of(rad):.1f}" y="{y0 + 14}" text-anchor="middle"'
            f' font-size="10" fill="#333">{rad:g}</text>'
        )
    top_pct = 100.0 * top_rad / nominal_p2p_rad
    for pct in _nice_ticks(top_pct):
        x = x0 + plot_w * pct / top_pct
        parts.append(
            f'<text class="tick" x="{x:.1f}" y="{S_PAD_T - 5}" text-anchor="middle"'
            f' font-size="10" fill="#333">{pct:g}</text>'
        )
    parts.append(
        f'<text class="axis-label" x="{x0 + plot_w / 2:.1f}" y="{SURV_H - 6}"'
        ' text-anchor="middle" font-size="11" fill="#222">amplitude on the reference DOF'
        ' (rad peak-to-peak)</text>'
    )
    parts.append(
        f'<text class="axis-label" x="{x0 + plot_w / 2:.1f}" y="{S_PAD_T - 20}"'
        ' text-anchor="middle" font-size="11" fill="#222">% of the nominal range'
        f' ({nominal_p2p_rad:.3f} rad)</text>'
    )
    parts.append(
        f'<text class="axis-label" x="12" y="{S_PAD_T + plot_h / 2:.1f}" text-anchor="middle"'
        f' font-size="11" fill="#222" transform="rotate(-90 12 {S_PAD_T + plot_h / 2:.1f})">'
        f'surviving fraction of {n_seeds} seeds</text>'
    )
    if criterion_fraction is not None:
        y = y_of(criterion_fraction)
        parts.append(
            f'<line class="criterion" x1="{x0}" y1="{y:.1f}" x2="{x0 + plot_w}" y2="{y:.1f}"'
            ' stroke="#b35900" stroke-dasharray="5 4">'
            f"<title>criterion: {criterion_fraction:g} of the seeds survive</title></line>"
        )
    if limit_rad is not None:
        x = x_of(limit_rad)
        label = "limit above the grid" if limit_above_grid else "limit"
        parts.append(
            f'<line class="limit" x1="{x:.1f}" y1="{S_PAD_T}" x2="{x:.1f}" y2="{y0}"'
            f' stroke="#c00" stroke-width="1.5"><title>{label}: {limit_rad:.3f} rad p2p'
            f" ({100.0 * limit_rad / nominal_p2p_rad:.1f} %)</title></line>"
        )
        parts.append(
            # Bottom right of the line: past the limit the curve has dropped, so this is clear.
            f'<text class="mark" x="{x + 3:.1f}" y="{y0 - 6}" text-anchor="start"'
            f' font-size="10" fill="#c00">{label} {limit_rad:.3f}</text>'
        )
    if maximum_rad is not None:
        x = x_of(maximum_rad)
        parts.append(
            f'<line class="maximum" x1="{x:.1f}" y1="{S_PAD_T}" x2="{x:.1f}" y2="{y0}"'
            f' stroke="#0a6" stroke-dasharray="2 3"><title>set maximum: {maximum_rad:.3f} rad'
            f" p2p ({100.0 * maximum_rad / nominal_p2p_rad:.1f} %)</title></line>"
        )
    points = " ".join(
        f"{x_of(a):.1f},{y_of(n / n_seeds):.1f}"
        for a, n in zip(amplitudes_rad, survivors, strict=True)
    )
    parts.append(
        f'<polyline class="curve" points="{points}" fill="none" stroke="#1f4e99"'
        ' stroke-width="1.5"/>'
    )
    for a, n in zip(amplitudes_rad, survivors, strict=True):
        parts.append(
            f'<circle class="point" cx="{x_of(a):.1f}" cy="{y_of(n / n_seeds):.1f}" r="3"'
            f' fill="#1f4e99"><title>{a:.3f} rad ({100.0 * a / nominal_p2p_rad:.1f} %):'
            f" {n} of {n_seeds} survived</title></circle>"
        )
    parts.append("</svg>")
    return "".join(parts)


def set_survival_curve(sset: StimulusSet) -> tuple[str | None, str | None]:
    """A set's survival curve (survivors per amplitude of its stability search) as SVG, or None
    and why there is none. Read through the manifest's typed stability section; a manifest made
    before `criterion_fraction` existed is drawn without the criterion's line."""
    manifest = sset.manifest or {}
    try:
        stability = StabilityInfo.model_validate(manifest.get("stability") or {})
        raw_scaling = manifest.get("scaling")
        scaling = ScalingInfo.model_validate(raw_scaling) if raw_scaling else None
    except ValidationError:
        return None, "no survival curve: the manifest's stability section does not validate"
    nominal = scaling.nominal_p2p_rad.get(scaling.reference_dof) if scaling else None
    nominal = nominal or sset.reference_nominal_p2p_rad
    if stability.curve_amplitudes_rad and stability.seeds and nominal:
        svg = survival_svg(
            list(stability.curve_amplitudes_rad),
            list(stability.curve_survivors),
            n_seeds=len(stability.seeds),
            nominal_p2p_rad=float(nominal),
            criterion_fraction=stability.criterion_fraction,
            limit_rad=stability.limit_rad_p2p,
            limit_above_grid=stability.limit_above_grid,
            maximum_rad=sset.maximum_rad_p2p,
            title=f"survival over {len(stability.seeds)} seeds against amplitude, set {sset.id}",
        )
        return svg, None
    how = str((manifest.get("maximum") or {}).get("how", ""))
    if how.startswith("given"):
        return None, "no survival curve: the maximum was given (--limit RAD)"
    if how.startswith("rule"):
        return None, f"no survival curve: the maximum was set by the {how}"
    if stability.limit_rad_p2p is not None:
        return None, "no survival curve: this set's manifest predates the curve fields"
    return None, f"no survival curve: the maximum came from {how or 'an unstated rule'}"


def scale_svg(amplitudes_rad: Sequence[float], scores: Sequence[float],
              scores_ci: Sequence[Sequence[float]], *, title: str,
              best_level: float | None = None) -> str:
    """A naturalness scale: the score of each level (log-strength, centred) against its
    amplitude (rad p2p on the reference DOF), its bootstrap CI as whiskers, the best level as a
    vertical line. Colours are SVG presentation attributes (the CSP forbids inline styles)."""
    n = len(scores)
    if n == 0 or len(amplitudes_rad) != n or len(scores_ci) != n:
        raise ValueError("amplitudes_rad, scores and scores_ci need one entry per level")
    lows = [float(c[0]) for c in scores_ci]
    highs = [float(c[1]) for c in scores_ci]
    y_lo, y_hi = min(lows + list(scores)), max(highs + list(scores))
    if y_hi - y_lo < 1e-9:
        y_lo, y_hi = y_lo - 1.0, y_hi + 1.0
    x_top = max(max(amplitudes_rad), 1e-9)
    plot_w = SURV_W - S_PAD_L - S_PAD_R
    plot_h = SURV_H - S_PAD_T - S_PAD_B
    x0, y0 = S_PAD_L, S_PAD_T + plot_h

    def x_of(rad: float) -> float:
        return x0 + plot_w * rad / x_top

    def y_of(v: float) -> float:
        return y0 - plot_h * (v - y_lo) / (y_hi - y_lo)

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="scale" viewBox="0 0 {SURV_W} {SURV_H}"'
        f' role="img" aria-label="{escape(title)}">', f"<title>{escape(title)}</title>",
        f'<line x1="{x0}" y1="{y0}" x2="{x0 + plot_w}" y2="{y0}" stroke="#444"/>',
        f'<line x1="{x0}" y1="{S_PAD_T}" x2="{x0}" y2="{y0}" stroke="#444"/>',
        f'<text x="{x0 + plot_w / 2:.1f}" y="{SURV_H - 6}" text-anchor="middle" font-size="11"'
        ' fill="#222">amplitude on the reference DOF (rad peak-to-peak)</text>',
        f'<text x="12" y="{S_PAD_T + plot_h / 2:.1f}" text-anchor="middle" font-size="11"'
        f' fill="#222" transform="rotate(-90 12 {S_PAD_T + plot_h / 2:.1f})">score'
        ' (log-strength)</text>',
    ]
    for rad in _nice_ticks(x_top):
        parts.append(f'<text x="{x_of(rad):.1f}" y="{y0 + 14}" text-anchor="middle"'
                     f' font-size="10" fill="#333">{rad:g}</text>')
    for v in (y_lo, (y_lo + y_hi) / 2, y_hi):
        parts.append(f'<text x="{x0 - 4}" y="{y_of(v) + 4:.1f}" text-anchor="end"'
                     f' font-size="10" fill="#333">{v:.2f}</text>')
    points = " ".join(f"{x_of(a):.1f},{y_of(s):.1f}" for a, s in zip(amplitudes_rad, scores,
                                                                       strict=True))
    parts.append(f'<polyline points="{points}" fill="none" stroke="#1f5fa8" stroke-width="2"/>')
    for k, (a, s, lo, hi) in enumerate(zip(amplitudes_rad, scores, lows, highs, strict=True)):
        x = x_of(a)
        parts.append(f'<line x1="{x:.1f}" y1="{y_of(lo):.1f}" x2="{x:.1f}" y2="{y_of(hi):.1f}"'
                     ' stroke="#1f5fa8" stroke-width="1"/>')
        parts.append(f'<circle cx="{x:.1f}" cy="{y_of(s):.1f}" r="3" fill="#1f5fa8">'
                     f'<title>level {k}: {s:.3f} [{lo:.3f}, {hi:.3f}]</title></circle>')
    if best_level is not None and n > 1:
        a = float(np.interp(best_level, range(n), amplitudes_rad))
        parts.append(f'<line x1="{x_of(a):.1f}" y1="{S_PAD_T}" x2="{x_of(a):.1f}" y2="{y0}"'
                     ' stroke="#b5462d" stroke-dasharray="4 3"><title>best level '
                     f'{best_level:.2f}</title></line>')
    parts.append("</svg>")
    return "".join(parts)


def psychometric_svg(points: Sequence[tuple[float, float, int]],
                     curve: Sequence[tuple[float, float]], *, title: str,
                     threshold: float | None = None,
                     threshold_ci: Sequence[float] | None = None) -> str:
    """A detection task's proportion correct per amplitude (points (rad, proportion, n), the
    dot's area growing with n) and a fitted psychometric curve (rad, P(correct)); the threshold
    as a dashed line with its CI as a band."""
    if not points and not curve:
        raise ValueError("nothing to plot: no points and no curve")
    x_top = max([p[0] for p in points] + [c[0] for c in curve] + [1e-9])
    plot_w = SURV_W - S_PAD_L - S_PAD_R
    plot_h = SURV_H - S_PAD_T - S_PAD_B
    x0, y0 = S_PAD_L, S_PAD_T + plot_h

    def x_of(rad: float) -> float:
        return x0 + plot_w * min(max(rad, 0.0), x_top) / x_top

    def y_of(p: float) -> float:
        return y0 - plot_h * (p - 0.4) / 0.6  # 0.4 to 1: a 2AFC task's range, guess at 0.5

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="psychometric" viewBox="0 0 {SURV_W}'
        f' {SURV_H}" role="img" aria-label="{escape(title)}">', f"<title>{escape(title)}</title>",
        f'<line x1="{x0}" y1="{y0}" x2="{x0 + plot_w}" y2="{y0}" stroke="#444"/>',
        f'<line x1="{x0}" y1="{S_PAD_T}" x2="{x0}" y2="{y0}" stroke="#444"/>',
        f'<text x="{x0 + plot_w / 2:.1f}" y="{SURV_H - 6}" text-anchor="middle" font-size="11"'
        ' fill="#222">amplitude on the reference DOF (rad peak-to-peak)</text>',
        f'<text x="12" y="{S_PAD_T + plot_h / 2:.1f}" text-anchor="middle" font-size="11"'
        f' fill="#222" transform="rotate(-90 12 {S_PAD_T + plot_h / 2:.1f})">proportion'
        ' correct</text>',
    ]
    for rad in _nice_ticks(x_top):
        parts.append(f'<text x="{x_of(rad):.1f}" y="{y0 + 14}" text-anchor="middle"'
                     f' font-size="10" fill="#333">{rad:g}</text>')
    for p in (0.5, 0.75, 1.0):
        parts.append(f'<text x="{x0 - 4}" y="{y_of(p) + 4:.1f}" text-anchor="end"'
                     f' font-size="10" fill="#333">{p:.2f}</text>')
    if threshold_ci is not None and None not in threshold_ci:
        lo, hi = x_of(float(threshold_ci[0])), x_of(float(threshold_ci[1]))
        parts.append(f'<rect x="{lo:.1f}" y="{S_PAD_T}" width="{max(hi - lo, 1):.1f}"'
                     f' height="{plot_h}" fill="#b5462d" fill-opacity="0.12"/>')
    if threshold is not None:
        parts.append(f'<line x1="{x_of(threshold):.1f}" y1="{S_PAD_T}" x2="{x_of(threshold):.1f}"'
                     f' y2="{y0}" stroke="#b5462d" stroke-dasharray="4 3"><title>threshold '
                     f'{threshold:.3f} rad</title></line>')
    if curve:
        line = " ".join(f"{x_of(a):.1f},{y_of(p):.1f}" for a, p in curve)
        parts.append(f'<polyline points="{line}" fill="none" stroke="#1f5fa8" stroke-width="2"/>')
    top_n = max([n for _a, _p, n in points] + [1])
    for a, p, n in points:
        r = 2.0 + 4.0 * (n / top_n) ** 0.5
        parts.append(f'<circle cx="{x_of(a):.1f}" cy="{y_of(p):.1f}" r="{r:.1f}" fill="#1f5fa8"'
                     f' fill-opacity="0.6"><title>{a:.3f} rad: {p:.2f} of {n}</title></circle>')
    parts.append("</svg>")
    return "".join(parts)
