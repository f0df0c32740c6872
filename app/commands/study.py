"""`stridelab study check FILE | open FILE | simulate FILE | keys`: validate a study file and
print its plan; open it (build and import its sets, create the experiment at a frozen version,
print the participant link); run its simulated pilot (simulated observers through the HTTP flow
and the planned model's power); or print the study file's keys table (docs/studies.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.commands import CliError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("study", help="study files: check one, or list their keys")
    actions = parser.add_subparsers(dest="study_command", metavar="ACTION", required=True)
    check = actions.add_parser(
        "check", help="validate a study file and print the plan: trials per participant, the "
        "order tables, the expected time and what the videos weigh")
    check.add_argument("file", type=Path, help="the study file (TOML)")
    check.add_argument("--media", type=Path, default=None,
                       help="where built sets are (default: the media folder of the settings)")
    check.set_defaults(handler=handle_check)
    opener = actions.add_parser(
        "open", help="build the study's missing sets, import them, create and open the "
        "experiment at a frozen version, and print the participant link")
    opener.add_argument("file", type=Path, help="the study file (TOML)")
    opener.add_argument("--admin", default=None,
                        help="the researcher account it is opened as (default: the only one)")
    opener.add_argument("--workers", type=int, default=None,
                        help="local worker processes for building sets (default: every core)")
    opener.set_defaults(handler=handle_open)
    pilot = actions.add_parser(
        "simulate", help="the simulated pilot: observers with a stated model take the study "
        "through the HTTP flow on a local server (a fresh database), then --runs more runs by "
        "direct calls; prints the planned model's estimates against the truth and the power")
    pilot.add_argument("file", type=Path, help="the study file (TOML)")
    pilot.add_argument("--participants", type=int, required=True, metavar="N")
    pilot.add_argument("--observer", default="mean=3,between_sd=1.5,within_sd=2",
                       metavar="SPEC", help="mean=3,between_sd=1.5,within_sd=2,effect=set:NAME="
                       "AMOUNT[,effect=block:NAME=AMOUNT][,catch_fail=SHARE] (levels); or, for "
                       "comparison and rating tasks, latent:mean=3,between_sd=1,width=3"
                       "[,within_sd=1] (a latent naturalness curve per observer); for adjust "
                       "and detect, ladder:mean=20,between_sd=4,within_sd=2[,start_pull=0.3]"
                       "[,threshold=0.3,slope=3,lapse=0.02,between_log_sd=0.3]")
    pilot.add_argument("--resamples", type=int, default=1000,
                       help="latent observers: bootstrap resamples per scale (default 1000)")
    pilot.add_argument("--runs", type=int, default=1, metavar="R",
                       help="simulated studies; the first through HTTP (default 1)")
    pilot.add_argument("--size", default=None, metavar="WxH",
                       help="build the sets given by request at this video size (e.g. 64x48): "
                       "observers answer from the levels, not the pixels")
    pilot.add_argument("--seed", type=int, default=0, help="the observers' seed (default 0)")
    pilot.add_argument("--workers", type=int, default=None,
                       help="local worker processes for building sets (default: every core)")
    pilot.add_argument("--json", action="store_true", help="print the report as JSON")
    pilot.set_defaults(handler=handle_simulate)
    keys = actions.add_parser("keys", help="print the study file's keys as a Markdown table")
    keys.set_defaults(handler=handle_keys)


def handle_check(args: argparse.Namespace) -> int:
    # Imported when the command runs, so that `stridelab --help` stays fast (app/cli.py).
    from app.commands.session import cli_settings
    from app.experiments.study_plan import format_plan, plan_study

    study = read_study(args.file)
    media = args.media if args.media is not None else cli_settings().media_dir
    print(format_plan(plan_study(study, Path(media))))
    return 0


def handle_keys(_args: argparse.Namespace) -> int:
    from app.experiments.study_file import study_keys_markdown

    print(study_keys_markdown(), end="")
    return 0


def read_study(path: Path):  # noqa: ANN202 - returns app.experiments.study_file.Study
    from app.experiments.study_file import StudyFileError, parse_study

    if not path.is_file():
        raise CliError(f"{path}: no such study file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CliError(f"{path}: cannot read it ({exc})") from None
    try:
        return parse_study(text, source=str(path))
    except StudyFileError as exc:
        raise CliError(f"{path}: {len(exc.problems)} problem(s):\n  "
                       + "\n  ".join(exc.problems)) from None


def handle_open(args: argparse.Namespace) -> int:
    # Imported when the command runs: the precompute pulls in MuJoCo (app/cli.py).
    from dataclasses import replace

    from sqlalchemy import select

    from app.commands.session import cli_session, cli_settings
    from app.experiments import ExperimentServiceError, prolific_link
    from app.experiments.studies import open_study
    from app.models import AdminUser, StimulusSet
    from app.stimuli.service import SetImportError, import_set
    from simulation.core.request import PrecomputeError
    from simulation.pipeline.build import build_set

    study = read_study(args.file)
    catch_sources = {c.source for c in study.catch if c.kind == "generated"}
    settings = cli_settings()
    media = Path(settings.media_dir)
    set_ids: dict[str, str] = {}
    with cli_session(settings) as session:
        for s in study.sets:
            if s.set_id is not None:
                if session.get(StimulusSet, s.set_id) is None:
                    folder = media / s.set_id
                    if not (folder / "manifest.json").is_file():
                        raise CliError(f"sets: {s.name}: no imported stimulus set {s.set_id} "
                                       f"(and none in {media})")
                    import_set(session, folder, media)
                set_ids[s.name] = s.set_id
                continue
            print(f"set {s.name}: building (or reusing) it", flush=True)
            request = s.request
            if s.name in catch_sources and not request.catch:
                request = replace(request, catch=True)  # a generated catch trial shows its clip
            try:
                folder = build_set(request, media, workers=args.workers)
                result = import_set(session, folder, media)
            except (PrecomputeError, SetImportError) as exc:
                raise CliError(f"sets: {s.name}: {exc}") from None
            set_ids[s.name] = result.set_id
            print(f"set {s.name}: {result.set_id}", flush=True)
        admins = list(session.scalars(select(AdminUser).order_by(AdminUser.id)))
        if args.admin is not None:
            admins = [a for a in admins if a.username == args.admin]
            if not admins:
                raise CliError(f"--admin: no researcher account {args.admin!r}")
        if len(admins) != 1:
            raise CliError("--admin: name the researcher account the study is opened as"
                           if admins else "no researcher account: `stridelab admin create` one")
        try:
            experiment = open_study(session, admins[0], study, set_ids)
        except ExperimentServiceError as exc:
            raise CliError(str(exc)) from None
        slug = experiment.slug
    print(f"study {slug} is open (version 1)")
    print(f"participant link: {settings.base_url}/e/{slug}")
    print(f"Prolific link:    {prolific_link(settings.base_url, slug)}")
    return 0


def _size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit()) or int(w) <= 0 or int(h) <= 0 \
            or int(w) % 2 or int(h) % 2:
        raise CliError(f"--size: expected WxH in even pixels (e.g. 64x48), got {text!r}")
    return int(w), int(h)


def handle_simulate(args: argparse.Namespace) -> int:
    import json

    from app.commands.session import cli_settings
    from app.pilot.latent import parse_latent
    from app.pilot.observers import ObserverError, parse_observer
    from app.pilot.psychophysics import parse_ladder
    from app.pilot.report import ladder_pilot_text, latent_pilot_text, pilot_text
    from app.pilot.service import PilotConfig, PilotError, run_pilot, with_size
    from simulation.core.request import PrecomputeError
    from simulation.pipeline.build import build_set

    study = read_study(args.file)
    size = _size(args.size)
    latent = None
    ladder = None
    try:
        if args.observer.startswith("latent:"):
            latent = parse_latent(args.observer.removeprefix("latent:"))
            spec = parse_observer("")
        elif args.observer.startswith("ladder:"):
            ladder = parse_ladder(args.observer.removeprefix("ladder:"))
            spec = parse_observer("")
        else:
            spec = parse_observer(args.observer)
    except (ObserverError, ValueError) as exc:
        raise CliError(f"--observer: {exc}") from None
    tasks = sorted({b.task for b in study.blocks if b.task != "pick_one"})
    ladder_tasks = [t for t in tasks if t in ("adjust", "detect")]
    if ladder_tasks and len(ladder_tasks) < len(tasks):
        raise CliError(f"--observer: the study mixes {', '.join(ladder_tasks)} with "
                       f"{', '.join(t for t in tasks if t not in ladder_tasks)} blocks; no one "
                       "observer answers both: simulate them as separate studies")
    if ladder_tasks and ladder is None:
        raise CliError(f"--observer: the study has {', '.join(ladder_tasks)} blocks, which "
                       "ladder observers answer: give --observer ladder:mean=20,between_sd=4,"
                       "within_sd=2,threshold=0.3")
    if ladder is not None and not ladder_tasks:
        raise CliError("--observer: ladder observers answer adjust and detect blocks; this "
                       "study has none")
    if tasks and not ladder_tasks and latent is None:
        raise CliError(f"--observer: the study has {', '.join(tasks)} blocks, which only latent "
                       "observers answer: give --observer latent:mean=3,between_sd=1,width=3")
    names = {s.name for s in study.sets}
    unknown = [f"{f}:{lv}" for f, lv in spec.effects if f == "set" and lv not in names]
    unknown += [f"{f}:{lv}" for f, lv in spec.effects
                if f == "block" and lv not in {b.name for b in study.blocks}]
    if unknown:
        raise CliError(f"--observer: effect on {', '.join(unknown)}, which the study does not "
                       "have")
    try:
        config = PilotConfig(args.participants, spec, args.runs, args.seed, latent=latent,
                             resamples=args.resamples, ladder=ladder).validated()
    except PilotError as exc:
        raise CliError(f"--{exc}") from None
    media = Path(cli_settings().media_dir)
    catch_sources = {c.source for c in study.catch if c.kind == "generated"}
    folders: dict[str, Path] = {}
    for s in study.sets:
        if s.set_id is not None:
            folder = media / s.set_id
            if not (folder / "manifest.json").is_file():
                raise CliError(f"sets: {s.name}: no built set {s.set_id} in {media}")
            folders[s.name] = folder
            continue
        request = with_size(s.request, size)
        if s.name in catch_sources and not request.catch:
            from dataclasses import replace

            request = replace(request, catch=True)
        print(f"set {s.name}: building (or reusing) it at {request.width}x{request.height}",
              file=sys.stderr, flush=True)
        try:
            folders[s.name] = build_set(request, media, workers=args.workers)
        except PrecomputeError as exc:
            raise CliError(f"sets: {s.name}: {exc}") from None
    try:
        # Progress on stderr, so that --json's stdout is the report alone.
        report = run_pilot(study, folders, media, config,
                           progress=lambda m: print(m, file=sys.stderr, flush=True))
    except PilotError as exc:
        raise CliError(str(exc)) from None
    report["size"] = f"{size[0]}x{size[1]}" if size else "as each set's request"
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(latent_pilot_text(report) if latent is not None
              else ladder_pilot_text(report) if ladder is not None else pilot_text(report))
    return 0 if report["export_check"]["matches"] else 1
