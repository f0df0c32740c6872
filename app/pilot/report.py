"""Plain-text rendering of a pilot's report."""

from __future__ import annotations

from typing import Any


def _f(x: Any, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def pilot_text(rep: dict[str, Any]) -> str:
    check = rep["export_check"]
    lines = [
        f"pilot of study {rep['study']}: {rep['participants']} observers x {rep['runs']} run(s),"
        f" seed {rep['seed']}; observer {rep['observer']}",
        f"sets ({rep.get('size', '')}): " + ", ".join(
            f"{name} {s['set_id']} ({s['levels']} levels)" for name, s in rep["sets"].items()),
        f"run 1 through HTTP ({check['wall_s']} s): {check['answers']} answers, "
        f"{check['rows']} exported rows, export "
        + ("equals the simulated answers" if check["matches"] else
           f"DIFFERS from the simulated answers, e.g. {check['mismatches'][:2]}"),
        f"runs 2..{rep['runs']} by direct calls: {rep['direct_runs_wall_s']} s"
        if rep["runs"] > 1 else "no direct runs (--runs 1)",
    ]
    if rep.get("outcome_note"):
        lines.append(f"note: {rep['outcome_note']}")
    lines += ["", f"planned model (fixed {' + '.join(rep['fixed'])}, random intercept per "
              "participant), over the runs fitted "
              f"({rep['runs_fitted']} of {rep['runs']}):",
              f"  {'term':<22} {'true':>6} {'run 1':>7} {'run 1 95% CI':<18} {'mean':>7} "
              f"{'CI covers':>9} {'p < 0.05':>9}"]
    for e in rep["effects"]:
        first = e["first_run"]
        lines.append(
            f"  {e['term'][:22]:<22} {e['true']:>6.2f} {first['estimate']:>7.3f} "
            f"[{first['ci'][0]:.3f}, {first['ci'][1]:.3f}]".ljust(60)
            + f" {e['mean_estimate']:>7.3f} {e['ci_covers_truth']:>4}/{e['runs']:<4} "
            f"{e['share_significant']:>8.1%}  ({e['kind']})")
    for err in rep.get("failed_fits", []):
        lines.append(f"  a run's fit failed: {err}")
    pp = rep.get("paired_power")
    if pp:
        lo, hi = pp["binomial_95_interval"]
        hits = f"{pp['simulated_paired_t_hits']}/{rep['runs']}"
        lines += ["", f"paired t-test of {pp['a']} and {pp['b']} (n = {pp['n']}): simulated power "
                  f"{pp['simulated_paired_t']:.1%} ({hits}); "
                  f"analytic {pp['analytic']:.1%} (d_z {_f(pp['d_z'])}, rounding and clipping "
                  f"included; {pp['analytic_continuous']:.1%} without); 95% binomial interval "
                  f"of the hits {lo}..{hi}: "
                  + ("within" if pp["within_interval"] else "OUTSIDE"),
                  f"the latent effect on the observed levels (rounding and clipping): "
                  f"E[D] = {pp['expected_difference']:.3f}; planned-model CIs covering it: "
                  f"{pp['ci_covers_expected_difference']}/{rep['runs_fitted']}"]
    return "\n".join(lines)


def latent_pilot_text(rep: dict[str, Any]) -> str:
    """The comparison-task pilot: run 1's scales through HTTP against the observers' true mean
    curve, then the direct runs' Spearman and best-level CI coverage."""
    check = rep["export_check"]
    lines = [
        f"pilot of study {rep['study']}: {rep['participants']} observers x {rep['runs']} run(s),"
        f" seed {rep['seed']}; observer {rep['observer']}",
        f"run 1 through HTTP ({check['wall_s']} s): {check['answers']} answers, "
        f"{check['rows']} exported trial rows, export "
        + ("equals the simulated answers" if check["matches"] else
           f"DIFFERS from the simulated answers, e.g. {check['mismatches'][:2]}"),
        "", "run 1 scales (Spearman with the true mean curve; best level with its 95% CI):",
    ]
    for s in rep["http_run"]["scales"]:
        lo, hi = s["best_level_ci"]
        lines.append(f"  {s['set']} {s['design']:9s} Spearman {_f(s['spearman_truth'])}, best "
                     f"level {_f(s['best_level'], 2)} [{_f(lo, 2)}, {_f(hi, 2)}]"
                     f"{'' if s['covers'] else ' (misses the true best level)'}")
    for a in rep["http_run"]["agreement"]:
        lines.append(f"  {a['set']}: {a['a']} vs {a['b']} Spearman {_f(a['spearman'])}")
    direct = rep.get("direct_runs")
    if direct:
        lines += ["", f"runs 2..{rep['runs']} by direct calls ({rep['direct_runs_wall_s']} s):"]
        for s in direct["scales"]:
            lines.append(f"  {s['set']} {s['design']:9s} Spearman median "
                         f"{_f(s['spearman_truth_median'])} (min {_f(s['spearman_truth_min'])}),"
                         f" best-level CI covers the truth in {s['covered']} of {s['of']}")
        for a in direct["agreement"]:
            lines.append(f"  {a['set']}: {a['a']} vs {a['b']} Spearman median "
                         f"{_f(a['spearman_median'])} (min {_f(a['spearman_min'])})")
    return "\n".join(lines)


def ladder_pilot_text(rep: dict[str, Any]) -> str:
    """The adjust and detect pilot: run 1 through HTTP against the observers' truth, then the
    direct runs' coverage of the adjustment mean."""
    check = rep["export_check"]
    lines = [
        f"pilot of study {rep['study']}: {rep['participants']} observers x {rep['runs']} run(s),"
        f" seed {rep['seed']}; observer {rep['observer']}",
        f"run 1 through HTTP ({check['wall_s']} s): {check['answers']} answers, export "
        + ("equals the simulated answers" if check["matches"] else
           f"DIFFERS from the simulated answers, e.g. {check['mismatches'][:2]}"),
    ]
    for a in rep["adjust"]:
        lo, hi = a["ci"]
        pull = a["start_pull"]
        lines.append(
            f"  adjust {a['set']}: mean final level {_f(a['mean_level'], 2)} [{_f(lo, 2)}, "
            f"{_f(hi, 2)}] {'covers' if a['covers'] else 'MISSES'} the true mean; start_level "
            + (f"slope {_f(pull['estimate'])} [{_f(pull['ci'][0])}, {_f(pull['ci'][1])}]"
               if pull else "slope not fitted"))
        if a["direct_runs"]:
            lines.append(f"    runs 2..{rep['runs']} by direct calls: the mean's CI covers the "
                         f"true mean in {a['direct_covered']} of {a['direct_runs']}")
    for d in rep["detect"]:
        pooled = d["pooled"]
        lines.append(
            f"  detect {d['block']}/{d['set']} ({d['method']}): the stored 95% intervals hold "
            f"the true threshold for {d['covered']} of {d['with_interval']} observers"
            + (f"; pooled threshold {_f(pooled['threshold_rad_p2p'])} rad "
               f"[{_f(pooled['threshold_ci_rad_p2p'][0])}, {_f(pooled['threshold_ci_rad_p2p'][1])}]"
               if "threshold_rad_p2p" in pooled else f"; pooled fit: {pooled.get('error')}"))
    return "\n".join(lines)
