"""`stridelab analyze --experiment SLUG [--compare SLUG2]`: the Table 2-style table, amplitudes,
histograms, distribution checks and tests; `stridelab analyze --study FILE`: a study's
within-subject analysis and planned model. Both from the same code as the dashboard and the API."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.commands import CliError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "analyze", help="print an experiment's Table 2 and tests (exclusions applied)"
    )
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--experiment", metavar="SLUG")
    which.add_argument("--study", type=Path, metavar="FILE",
                       help="a study file: analyse the study opened from it (its slug)")
    parser.add_argument(
        "--compare",
        metavar="SLUG2",
        help="also compare with this experiment (or SLUG:CONDITION_ID)",
    )
    parser.add_argument(
        "--pool",
        nargs="+",
        metavar="SEL",
        help="also pool these experiments (or SLUG:CONDITION_ID) into one row, the paper's All",
    )
    parser.add_argument(
        "--half-width",
        type=float,
        metavar="LEVELS",
        help="sample-size planner: n for this 95%% CI half-width",
    )
    parser.add_argument("--bootstrap-seed", type=int, default=None, metavar="SEED")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    # Imported when the command runs, so that `stridelab --help` stays fast (app/cli.py).
    from app.analysis import report, selection, text
    from app.commands.session import cli_session
    from app.experiments import get_experiment

    if args.study is not None:
        if args.compare or args.pool or args.half_width is not None:
            raise CliError("--study: --compare, --pool and --half-width are for --experiment")
        return _study(args)
    if args.half_width is not None and not args.half_width > 0:
        raise CliError("--half-width must be a positive number of levels")
    if args.bootstrap_seed is not None and args.bootstrap_seed < 0:
        raise CliError("--bootstrap-seed must be >= 0")
    seed = report.DEFAULT_BOOTSTRAP_SEED if args.bootstrap_seed is None else args.bootstrap_seed
    with cli_session() as session:
        experiment = get_experiment(session, args.experiment)
        if experiment is None:
            raise CliError(f"--experiment: no experiment {args.experiment!r}")
        rep = report.experiment_report(
            session, experiment, seed, planner_half_width=args.half_width
        )
        comparison = None
        if args.compare:
            try:
                compared = selection.compare(session, args.experiment, args.compare)
            except report.AnalysisError as exc:
                raise CliError(f"--compare: {exc}") from None
            comparison = {
                "a": compared.label_a,
                "b": compared.label_b,
                **compared.tests(),
                "rows": compared.rows(seed),
            }
        pooled = None
        if args.pool:
            try:
                pool = selection.pool(session, args.pool)
            except selection.PoolError:
                raise CliError(
                    "--pool: the selections must have the same number of levels"
                ) from None
            except report.AnalysisError as exc:
                raise CliError(f"--pool: {exc}") from None
            rows = pool.part_rows("p", seed) + [pool.row("pooled", "All", seed)]
            pooled = {"rows": rows, "distribution": pool.distribution()}
    if args.json:
        print(json.dumps({"report": rep, "compare": comparison, "pool": pooled}, indent=2))
        return 0
    print(text.full_report(rep))
    if rep["planner"] and rep["planner"].get("requested"):
        r = rep["planner"]["requested"]
        print(f"  requested +-{r['half_width']} levels: n = {r['n']}")
    if comparison:
        print("\ncomparison:")
        print(text.table2(comparison["rows"]))
        print(text.tests(comparison, comparison["a"], comparison["b"]))
    if pooled:
        print("\npooled:")
        print(text.table2(pooled["rows"]))
        print(text.distribution("All", pooled["distribution"]))
    return 0


def _study(args: argparse.Namespace) -> int:
    from app.analysis.report import AnalysisError
    from app.analysis.study_report import study_report
    from app.analysis.study_text import study_report_text
    from app.commands.session import cli_session
    from app.commands.study import read_study
    from app.experiments import get_experiment

    study = read_study(args.study)
    with cli_session() as session:
        experiment = get_experiment(session, study.slug)
        if experiment is None:
            raise CliError(f"--study: no study {study.slug!r} is open here (open it with "
                           "`stridelab study open FILE`)")
        try:
            rep = study_report(session, experiment)
        except AnalysisError as exc:
            raise CliError(f"--study: {exc}") from None
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        print(study_report_text(rep))
    return 0
