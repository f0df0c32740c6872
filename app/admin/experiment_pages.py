"""Researcher pages for experiments under /admin: create, edit, versions, conditions, open,
close, preview, results, participants, comparisons and pooled rows, and the downloads (the same
exports as the API)."""

from __future__ import annotations

import math
from typing import Annotated, Any
from urllib.parse import quote

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi import Path as FPath
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from pydantic import ValidationError
from sqlalchemy.orm import Session

from app import experiments as svc
from app.admin.rendering import MAX_ID, page_admin, render, see_other
from app.analysis import (
    plots,
    psychophysics,
    queries,
    report,
    selection,
    stats,
    study_report,
    task_scales,
)
from app.api import exports
from app.auth import require_admin, require_csrf
from app.deps import SESSION
from app.experiments.exclusions import ExclusionRules
from app.i18n import DEFAULT_LANGUAGE, available_languages
from app.models import AdminUser, Experiment, StimulusSet
from app.participation.gate import gate_minimum

guarded = APIRouter(prefix="/admin", dependencies=[Depends(require_admin)])


def _experiment_or_404(session: Session, slug: str) -> Experiment:
    experiment = svc.get_experiment(session, slug)
    if experiment is None:
        raise HTTPException(status_code=404, detail=f"no experiment {slug!r}")
    return experiment


# --- experiments ---------------------------------------------------------------------------

TRANSLATED_FIELDS = ("title", "consent_text", "instructions_text")
LANGUAGE_NAMES = {"en": "English", "de": "German (Deutsch)"}


def _form_input(form: Any) -> dict[str, Any]:
    def text(name: str) -> str:
        value = form.get(name, "")
        return value if isinstance(value, str) else ""

    def integer(name: str, default: int) -> int | str:
        raw = text(name).strip()
        if not raw:
            return default
        try:
            return int(raw)
        except ValueError:
            return raw  # pydantic names the field in its error

    dropped = text("max_dropped_frame_fraction").strip()
    rules: dict[str, Any] = {
        "require_all_ended": text("require_all_ended") == "on",
        "exclude_rate_changed": text("exclude_rate_changed") == "on",
        "exclude_hidden_while_playing": text("exclude_hidden_while_playing") == "on",
        "exclude_small_display": text("exclude_small_display") == "on",
        "max_dropped_frame_fraction": None,
    }
    if dropped:
        try:
            rules["max_dropped_frame_fraction"] = float(dropped)
        except ValueError:
            rules["max_dropped_frame_fraction"] = dropped
    return {
        "title": text("title").strip(),
        "slug": text("slug").strip(),
        "consent_text": text("consent_text"),
        "instructions_text": text("instructions_text"),
        "design": text("design") or "pick_one",
        "display_order": text("display_order") or "increasing",
        "label_base": integer("label_base", 0),
        "assignment_timeout_min": integer("assignment_timeout_min", 30),
        "completion_code": text("completion_code").strip(),
        "redirect_url": text("redirect_url").strip(),
        "exclude_experiments": [
            s.strip() for s in text("exclude_experiments").split(",") if s.strip()
        ],
        "exclusion_rules": rules,
        "display_width_px": integer("display_width_px", 480),
        "display_height_px": integer("display_height_px", 360),
        "device_gate": text("device_gate") == "on",
        "language": text("language") or DEFAULT_LANGUAGE,
        "browser_language": text("browser_language") == "on",
        "translations": _translations_of(form, text),
    }


def _translations_of(form: Any, text: Any) -> dict[str, dict[str, str]]:
    """The form's texts per extra language (`<field>__<language>`); a language whose three
    fields are all empty is none."""
    out: dict[str, dict[str, str]] = {}
    for language in available_languages():
        texts = {f: text(f"{f}__{language}") for f in TRANSLATED_FIELDS}
        texts["title"] = texts["title"].strip()
        if any(v.strip() for v in texts.values()):
            out[language] = texts
    return out


def _edit_page(
    request: Request,
    values: dict[str, Any],
    errors: dict[str, str],
    experiment: Experiment | None,
    status_code: int = 200,
) -> HTMLResponse:
    return render(
        request,
        "admin/experiment_form.html",
        {"values": values, "errors": errors, "experiment": experiment,
         "languages": available_languages(), "language_names": LANGUAGE_NAMES},
        status_code=status_code,
    )


@guarded.get("/experiments/new", response_class=HTMLResponse)
def new_experiment(request: Request, admin: AdminUser = Depends(page_admin)) -> HTMLResponse:
    return _edit_page(request, svc.ExperimentInput.blank_values(), {}, None)


@guarded.post("/experiments", dependencies=[Depends(require_csrf)])
async def create_experiment(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> Response:
    values = _form_input(await request.form())
    try:
        data = svc.ExperimentInput.model_validate(values)
        experiment = svc.create_experiment(session, admin, data)
    except ValidationError as exc:
        return _edit_page(request, values, svc.explain(exc), None, 422)
    except svc.ExperimentServiceError as exc:
        return _edit_page(request, values, svc.service_error_fields(exc), None, 422)
    return see_other(f"/admin/experiments/{experiment.slug}")


@guarded.get("/experiments/{slug}", response_class=HTMLResponse)
def experiment_page(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
    error: str = "",
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    settings = request.app.state.settings
    conditions = svc.conditions_of(session, experiment)
    return render(
        request,
        "admin/experiment.html",
        {
            "experiment": experiment,
            "conditions": conditions,
            "set_titles": {c.stimulus_set_id: getattr(session.get(StimulusSet, c.stimulus_set_id),
                                                      "title", "") for c in conditions},
            "versions": svc.versions_of(session, experiment),
            "counts": svc.participant_counts(session, experiment),
            "link": svc.prolific_link(settings.base_url, experiment.slug),
            "sets": svc.sets_to_add(session, experiment),
            "rules": ExclusionRules.model_validate(experiment.exclusion_rules or {}).describe(),
            "error": error[:300],
            "gate_minimum": gate_minimum(experiment.display_width_px,
                                         experiment.display_height_px),
        },
    )


@guarded.get("/experiments/{slug}/edit", response_class=HTMLResponse)
def edit_experiment_form(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    return _edit_page(request, svc.settings_of(experiment), {}, experiment)


@guarded.post("/experiments/{slug}/edit", dependencies=[Depends(require_csrf)])
async def edit_experiment(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> Response:
    experiment = _experiment_or_404(session, slug)
    values = _form_input(await request.form())
    values["slug"] = experiment.slug
    try:
        data = svc.ExperimentInput.model_validate(values)
        svc.update_experiment(session, admin, experiment, data)
    except ValidationError as exc:
        return _edit_page(request, values, svc.explain(exc), experiment, 422)
    except svc.ExperimentServiceError as exc:
        return _edit_page(request, values, svc.service_error_fields(exc), experiment, 422)
    return see_other(f"/admin/experiments/{slug}")


def _redirect_with_error(slug: str, exc: Exception) -> RedirectResponse:
    return see_other(f"/admin/experiments/{slug}?error={quote(str(exc))}")


@guarded.post("/experiments/{slug}/conditions", dependencies=[Depends(require_csrf)])
async def add_condition(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> Response:
    experiment = _experiment_or_404(session, slug)
    form = await request.form()
    try:
        data = svc.ConditionInput.model_validate(
            {
                "stimulus_set_id": str(form.get("stimulus_set_id", "")),
                "label": str(form.get("label", "")).strip(),
                "target_n": str(form.get("target_n", "10")).strip() or "10",
            }
        )
        svc.add_condition(session, admin, experiment, data)
    except ValidationError as exc:
        return _redirect_with_error(
            slug, "; ".join(f"{k}: {v}" for k, v in svc.explain(exc).items())
        )
    except svc.ExperimentServiceError as exc:
        return _redirect_with_error(slug, exc)
    return see_other(f"/admin/experiments/{slug}")


@guarded.post(
    "/experiments/{slug}/conditions/{condition_id}/{action}", dependencies=[Depends(require_csrf)]
)
def toggle_condition(
    slug: str,
    condition_id: Annotated[int, FPath(ge=1, le=MAX_ID)],
    action: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> Response:
    if action not in ("activate", "deactivate"):
        raise HTTPException(status_code=404, detail="action must be activate or deactivate")
    experiment = _experiment_or_404(session, slug)
    try:
        svc.set_condition_active(session, admin, experiment, condition_id, action == "activate")
    except svc.ExperimentServiceError as exc:
        return _redirect_with_error(slug, exc)
    return see_other(f"/admin/experiments/{slug}")


@guarded.post("/experiments/{slug}/{action}", dependencies=[Depends(require_csrf)])
def open_or_close(
    slug: str,
    action: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> Response:
    experiment = _experiment_or_404(session, slug)
    try:
        if action == "open":
            svc.open_experiment(session, admin, experiment)
        elif action == "close":
            svc.close_experiment(session, admin, experiment)
        else:
            raise HTTPException(status_code=404, detail="action must be open or close")
    except svc.ExperimentServiceError as exc:
        return _redirect_with_error(slug, exc)
    return see_other(f"/admin/experiments/{slug}")


@guarded.get("/experiments/{slug}/preview")
def preview(
    slug: str, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> Response:
    """The participant flow, as a flagged preview participant (never counted)."""
    experiment = _experiment_or_404(session, slug)
    return see_other(f"/e/{experiment.slug}?preview=1")


# --- results -------------------------------------------------------------------------------


def _parse_half_width(raw: str) -> float | None:
    if not raw:
        return None
    try:
        value = float(raw)
    except ValueError:
        raise HTTPException(status_code=422, detail="half_width: must be a number") from None
    if not (value > 0 and math.isfinite(value)):
        raise HTTPException(status_code=422, detail="half_width: must be a positive number")
    if value < stats.MIN_HALF_WIDTH_LEVELS:
        raise HTTPException(status_code=422, detail=(
            f"half_width: at least {stats.MIN_HALF_WIDTH_LEVELS} levels"))
    return value


@guarded.get("/experiments/{slug}/results", response_class=HTMLResponse)
def results_page(
    request: Request,
    slug: str,
    half_width: str = "",
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    hw = _parse_half_width(half_width)
    data = report.load(session, experiment)
    rep = report.experiment_report(session, experiment, data=data, planner_half_width=hw)
    return render(
        request,
        "admin/results.html",
        {
            "experiment": experiment,
            "rep": rep,
            "charts": plots.report_histograms(rep, experiment.label_base),
            "excluded": svc.participant_rows(
                session, experiment, data.excluded, only_excluded=True
            ),
            "label_base": experiment.label_base,
        },
    )


@guarded.get("/experiments/{slug}/study-analysis", response_class=HTMLResponse)
def study_analysis_page(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    try:
        rep = study_report.study_report(session, experiment)
    except report.AnalysisError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    return render(request, "admin/study_analysis.html", {"experiment": experiment, "rep": rep})


@guarded.get("/experiments/{slug}/participants", response_class=HTMLResponse)
def participants_page(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    rows = svc.participant_rows(session, experiment, queries.exclusions(session, experiment))
    return render(
        request,
        "admin/participants.html",
        {"experiment": experiment, "rows": rows, "label_base": experiment.label_base},
    )


@guarded.get("/compare", response_class=HTMLResponse)
def compare_page(
    request: Request,
    a: str = "",
    b: str = "",
    pool: str = "",
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    """Compare two experiments or conditions (`a`, `b`: `slug`, its conditions pooled, or
    `slug:condition_id`), and pool several into one row (`pool`: comma-separated selections;
    the paper's "All")."""
    result = None
    pooled = None
    error = ""
    selections = [p.strip() for p in pool.split(",") if p.strip()]
    try:
        if a and b:
            result = _comparison_context(selection.compare(session, a, b))
        if selections:
            pooled = _pool_context(
                selection.pool(session, selections, max_selections=selection.MAX_POOLED)
            )
    except selection.PoolError as exc:
        error = f"pool: {exc}"
    except report.AnalysisError as exc:
        error = str(exc)
    return render(
        request,
        "admin/compare.html",
        {
            "experiments": svc.list_experiments(session, "slug"),
            "result": result,
            "pooled": pooled,
            "error": error,
            "a": a,
            "b": b,
            "pool": pool,
        },
        status_code=422 if error else 200,
    )


def _comparison_context(comparison: selection.Comparison) -> dict[str, Any]:
    return {
        "a": comparison.label_a,
        "b": comparison.label_b,
        "rows": comparison.rows(report.DEFAULT_BOOTSTRAP_SEED),
        "tests": comparison.tests(),
    }


def _pool_context(pooled: selection.Pool) -> dict[str, Any]:
    seed = report.DEFAULT_BOOTSTRAP_SEED
    label = "All: " + pooled.joined_label
    return {
        "rows": pooled.part_rows("part-", seed) + [pooled.row("pooled", label, seed)],
        "distribution": pooled.distribution(),
        "chart": plots.histogram_svg(pooled.total, title=label) if pooled.total.sum() else "",
    }


# --- downloads (the same exports as the API) -------------------------------------------------


@guarded.get("/experiments/{slug}/export.{fmt}")
def export_download(
    request: Request,
    slug: str,
    fmt: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> Response:
    experiment = _experiment_or_404(session, slug)
    if fmt not in ("csv", "json", "zip"):
        raise HTTPException(status_code=404, detail="format must be csv, json or zip")
    return exports.export_response(request.app, session, experiment, fmt, exports.Filters())


@guarded.get("/experiments/{slug}/scales", response_class=HTMLResponse)
def scales_page(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    try:
        rep = task_scales.task_scales(session, experiment)
    except task_scales.NotAStudyError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    charts: dict[str, str] = {}
    for s in rep["sets"]:
        for sc in s["scales"]:
            if "scores" in sc:
                charts[f"{s['set']}:{sc['design']}"] = plots.scale_svg(
                    s["amplitudes_rad_p2p"], sc["scores"], sc["scores_ci"],
                    title=f"{s['set']}: {sc['design']} scale", best_level=sc["best_level"])
        if s["pick_one_counts"] and sum(s["pick_one_counts"]):
            charts[f"{s['set']}:histogram"] = plots.histogram_svg(
                s["pick_one_counts"], title=f"{s['set']}: pick_one choices")
    return render(request, "admin/scales.html",
                  {"experiment": experiment, "rep": rep, "charts": charts})


@guarded.get("/experiments/{slug}/psychophysics", response_class=HTMLResponse)
def psychophysics_page(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    try:
        rep = psychophysics.psychophysics(session, experiment)
    except psychophysics.NotAStudyError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    charts: dict[str, str] = {}
    for a in rep["adjust"]:
        if sum(a["histogram"]):
            charts[f"adjust:{a['set']}"] = plots.histogram_svg(
                a["histogram"], title=f"{a['set']}: final levels", highlight=a["modes"])
    for d in rep["detect"]:
        charts[f"detect:{d['block']}:{d['set']}"] = plots.psychometric_svg(
            [(p["amplitude_rad_p2p"], p["proportion_correct"], p["n"]) for p in d["per_level"]],
            psychophysics.pooled_curve(d), title=f"{d['set']}: proportion correct",
            threshold=d["pooled"].get("threshold_rad_p2p"),
            threshold_ci=d["pooled"].get("threshold_ci_rad_p2p"))
    return render(request, "admin/psychophysics.html",
                  {"experiment": experiment, "rep": rep, "charts": charts})
