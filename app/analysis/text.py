"""Plain-text rendering of an analysis report (the CLI's Table 2 and tests)."""

from __future__ import annotations

import math
from typing import Any


def _f(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _ci(pair: list[Any]) -> str:
    if not pair or pair[0] is None:
        return "-"
    return f"[{pair[0]:.3f}, {pair[1]:.3f}]"


def table2(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'condition':<28} {'n':>5} {'x-hat':>6} {'S_x':>5}  {'mode':<10} {'median':>6}  "
        f"{'95% CI (t)':<17} {'95% CI (bootstrap)':<17}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        modes = ",".join(str(m) for m in r["modes"]) + (" (tie)" if len(r["modes"]) > 1 else "")
        lines.append(
            f"{r['label'][:28]:<28} {r['n']:>5} {_f(r['mean']):>6} {_f(r['sd']):>5}  "
            f"{modes or '-':<10} {_f(r['median'], 1):>6}  {_ci(r['ci_t']):<17} "
            f"{_ci(r['ci_bootstrap']):<17}"
        )
    return "\n".join(lines)


def amplitudes(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'condition':<28} {'fraction':>8} {'rad p2p':>8} {'% nominal':>9}  95% CI (rad p2p)"]
    for r in rows:
        a = r.get("amplitude")
        if not a or not a.get("mean"):
            continue
        ci = a["ci_t"]
        ci_text = f"[{ci[0]['rad_p2p']:.3f}, {ci[1]['rad_p2p']:.3f}]" if ci[0] else "-"
        m = a["mean"]
        lines.append(
            f"{r['label'][:28]:<28} {m['fraction_of_maximum']:>8.3f} "
            f"{m['rad_p2p']:>8.3f} {m['pct_of_nominal']:>9.1f}  {ci_text}"
        )
    return "\n".join(lines) if len(lines) > 1 else ""


def histogram(row: dict[str, Any], width: int = 40) -> str:
    counts = row["counts"]
    top = max(counts) or 1
    lines = [f"choices, {row['label']}:"]
    for k, n in enumerate(counts):
        lines.append(f"  {k:>2} | {'#' * round(width * n / top):<{width}} {n}")
    return "\n".join(lines)


def tests(c: dict[str, Any], a: str, b: str) -> str:
    if "error" in c:
        return f"{a} vs {b}: {c['error']}"
    lines = [
        f"{a} vs {b} (n {c['n1']} and {c['n2']}):",
        f"  Student's t   t = {_f(c['student']['t'], 3)}, df = {_f(c['student']['df'], 0)}, "
        f"p = {_f(c['student']['p'], 4)}",
        f"  Welch's t     t = {_f(c['welch']['t'], 3)}, df = {_f(c['welch']['df'], 1)}, "
        f"p = {_f(c['welch']['p'], 4)}",
        f"  Hedges' g     {_f(c['hedges_g'], 3)}",
        f"  Mann-Whitney  U = {_f(c['mann_whitney']['u'], 1)}, p = {_f(c['mann_whitney']['p'], 4)}",
        f"  chi-square    {_f(c['chi_square_homogeneity']['statistic'], 3)}, "
        f"df = {c['chi_square_homogeneity']['df']}, "
        f"p = {_f(c['chi_square_homogeneity']['p'], 4)}",
    ]
    lines += [f"  warning: {w}" for w in c["chi_square_homogeneity"]["warnings"]]
    return "\n".join(lines)


def distribution(key: str, d: dict[str, Any]) -> str:
    chi = d["chi_square_normal"]
    sw = d["shapiro_wilk"]
    bim = d["bimodality"]
    parts = [f"{key}:"]
    if "error" in chi:
        parts.append(f"  normal fit: {chi['error']}")
    else:
        parts.append(
            f"  normal fit: chi-square {_f(chi['statistic'])}, df {chi['df']}, "
            f"p = {_f(chi['p'], 3)}"
        )
        parts += [f"    warning: {w}" for w in chi["warnings"]]
    parts.append(
        f"  Shapiro-Wilk: {sw['note']}"
        if sw["note"]
        else f"  Shapiro-Wilk: W = {_f(sw['w'], 3)}, p = {_f(sw['p'], 3)}"
    )
    if "error" in bim:
        parts.append(f"  bimodality: {bim['error']}")
    else:
        flag = " (> 5/9: bimodal or flat)" if bim["suggests_bimodal"] else ""
        parts.append(f"  Sarle's bimodality coefficient: {_f(bim['sarle_coefficient'], 3)}{flag}")
    return "\n".join(parts)


def full_report(rep: dict[str, Any]) -> str:
    e = rep["experiment"]
    rows = rep["conditions"] + (
        [rep["pooled"]] if rep["pooled"] and "counts" in rep["pooled"] else []
    )
    out = [
        f"experiment {e['slug']}: {e['title']} (version {e['version']}, {e['status']})",
        f"exclusion rules: {'; '.join(rep['exclusions']['stated'])}; "
        f"excluded: {rep['exclusions']['n_excluded']}",
        *(
            [
                "WARNING: exclusion rules changed after data arrived (versions "
                + ", ".join(str(v) for v in rep["exclusions"]["changed_after_data"])
                + " were seen under other rules)"
            ]
            if rep["exclusions"].get("changed_after_data")
            else []
        ),
        "",
        table2(rows),
        "",
    ]
    amp = amplitudes(rows)
    if amp:
        out += ["amplitude of the mean level (reference DOF):", amp, ""]
    out += [histogram(r) for r in rows if r["n"]]
    f = rep["funnel"]
    out += [
        "",
        f"funnel: arrived {f['arrived']}, consented {f['consented']}, "
        f"watched {f['watched']}, chose {f['chose']}; median time to choose "
        f"{_f(rep['median_time_to_choose_s'], 1)} s",
    ]
    out += ["", "distribution checks:"] + [
        distribution(k, d) for k, d in rep["distribution"].items()
    ]
    for c in rep["comparisons"]:
        out += ["", tests(c, c["a"], c["b"])]
    p = rep["planner"]
    if p:
        out += [
            "",
            f"sample-size planner (SD {p['sd']:.2f}; now n = {p['current_n']}, "
            f"half-width {_f(p['current_half_width'])} levels):",
        ]
        out += [f"  +-{r['half_width']} levels: n = {r['n']}" for r in p["rows"]]
    return "\n".join(out)
