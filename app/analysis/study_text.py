"""Plain-text rendering of a study analysis (`stridelab analyze --study FILE`)."""

from __future__ import annotations

from typing import Any

from app.analysis.text import _ci, _f


def _p(value: Any) -> str:
    if value is None:
        return "-"
    return "<0.001" if value < 0.001 else f"{value:.3f}"


def _model(name: str, fit: dict[str, Any]) -> list[str]:
    if "error" in fit:
        return [f"{name}: not fitted: {fit['error']}"]
    lines = [f"{name} ({fit['method']}): {fit['n_participants']} participants, "
             f"{fit['n_rows']} rows" + ("" if fit["converged"] else ", NOT CONVERGED")]
    if fit.get("reference"):
        lines.append("  reference: " + ", ".join(f"{k} = {v}" for k, v in fit["reference"].items()))
    lines.append(f"  {'term':<24} {'estimate':>9} {'SE':>7}  {'95% CI':<19} {'p':>7}")
    for c in fit["coefficients"]:
        lines.append(f"  {c['name'][:24]:<24} {_f(c['estimate'], 3):>9} {_f(c['se'], 3):>7}  "
                     f"{_ci(c['ci']):<19} {_p(c['p']):>7}")
    if "random_intercept_variance" in fit:
        lines.append(f"  participant intercept variance {_f(fit['random_intercept_variance'], 3)}"
                     f", residual variance {_f(fit['residual_variance'], 3)}")
    for w in fit.get("warnings", []):
        lines.append(f"  warning: {w}")
    return lines


def study_report_text(rep: dict[str, Any]) -> str:
    a = rep["analysis"]
    parts = rep["participants"]
    lines = [
        f"study {rep['experiment']['slug']}: outcome {a['outcome']}, fixed "
        f"{' + '.join(a['fixed']) or '(none)'}, random intercept per {a['random_intercept']}",
        f"participants: {parts['with_trials']} with trials, {parts['excluded']} excluded, "
        f"{parts['used']} used; rows: {rep['rows']['used']} of {rep['rows']['main']} main trials",
        "",
        f"{'set':<20} {'people':>6} {'rows':>5} {'mean':>7} {'SD':>6}  95% CI (t)",
    ]
    for s in rep["sets"]:
        lines.append(f"{s['set'][:20]:<20} {s['participants']:>6} {s['rows']:>5} "
                     f"{_f(s['mean'], 3):>7} {_f(s['sd'], 3):>6}  {_ci(s['ci95'])}")
    if rep["paired"]:
        lines += ["", "within-subject pairs (first presentation; b - a):",
                  f"  {'a':<12} {'b':<12} {'n':>4} {'diff':>7}  {'95% CI':<19} {'t':>7} "
                  f"{'p':>7} {'p Holm':>7} {'W':>7} {'p':>7}  d_z [95% CI]"]
        for e in rep["paired"]:
            if "error" in e:
                lines.append(f"  {e['a'][:12]:<12} {e['b'][:12]:<12} {e['n']:>4}  {e['error']}")
                continue
            lines.append(
                f"  {e['a'][:12]:<12} {e['b'][:12]:<12} {e['n']:>4} "
                f"{_f(e['mean_difference'], 3):>7}  {_ci(e['difference_ci']):<19} "
                f"{_f(e['t'], 3):>7} {_p(e['p_t']):>7} {_p(e.get('p_t_holm')):>7} "
                f"{_f(e['wilcoxon_w'], 1):>7} {_p(e['p_wilcoxon']):>7}  "
                f"{_f(e['d_z'], 3)} {_ci(e['d_z_ci'])}")
    for f in rep["friedman"]:
        if "error" in f:
            lines.append(f"Friedman, block {f['block']}: {f['error']}")
        else:
            lines.append(f"Friedman, block {f['block']} ({', '.join(f['sets'])}): chi2({f['df']})"
                         f" = {_f(f['chi2'], 3)}, p = {_p(f['p'])}, n = {f['n']}, "
                         f"Kendall's W = {_f(f['kendall_w'], 3)}")
    for c in rep["consistency"]:
        if "error" in c:
            lines.append(f"consistency, set {c['set']}: {c['error']}")
        else:
            lines.append(f"consistency, set {c['set']}: n = {c['n']}, Spearman "
                         f"{_f(c['spearman'], 3)} {_ci(c['spearman_ci'])}, identical "
                         f"{c['identical']}/{c['n']} = {_f(c['identical_share'], 3)} "
                         f"{_ci(c['identical_ci'])}")
    lines += ["", *_model("planned model", rep["mixed_model"]), "",
              *_model("ordinal alternative", rep["ordinal_model"])]
    return "\n".join(lines)
