"""`stridelab analyze --experiment SLUG [--compare SLUG2]`: the Table 2-style table, amplitudes,
histograms, distribution checks and tests, from the same code as the dashboard."""

from __future__ import annotations

import argparse
import json

from app.cli import CliError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "analyze", help="print an experiment's Table 2 and tests (exclusions applied)"
    )
    parser.add_argument("--experiment", required=True, metavar="SLUG")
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
    from sqlalchemy import select

    from app.admin.cli_db import cli_session
    from app.analysis import report, text
    from app.analysis.selection import padded, selection_counts
    from app.models import Experiment

    if args.half_width is not None and not args.half_width > 0:
        raise CliError("--half-width must be a positive number of levels")
    if args.bootstrap_seed is not None and args.bootstrap_seed < 0:
        raise CliError("--bootstrap-seed must be >= 0")
    seed = report.DEFAULT_BOOTSTRAP_SEED if args.bootstrap_seed is None else args.bootstrap_seed
    with cli_session() as session:
        experiment = session.scalar(select(Experiment).where(Experiment.slug == args.experiment))
        if experiment is None:
            raise CliError(f"--experiment: no experiment {args.experiment!r}")
        rep = report.experiment_report(
            session, experiment, seed, planner_half_width=args.half_width
        )
        comparison = None
        if args.compare:
            try:
                a, la = selection_counts(session, args.experiment)
                b, lb = selection_counts(session, args.compare)
            except report.AnalysisError as exc:
                raise CliError(f"--compare: {exc}") from None
            a, b = padded(a, b)
            comparison = {
                "a": la,
                "b": lb,
                **report.comparison_dict(a, b),
                "rows": [
                    report.summary_row("a", la, a, None, seed),
                    report.summary_row("b", lb, b, None, seed),
                ],
            }
        pooled = None
        if args.pool:
            try:
                parts = [selection_counts(session, sel) for sel in args.pool]
            except report.AnalysisError as exc:
                raise CliError(f"--pool: {exc}") from None
            if len({c.size for c, _ in parts}) != 1:
                raise CliError("--pool: the selections must have the same number of levels")
            import numpy as np

            total = np.sum([c for c, _ in parts], axis=0)
            rows = [
                report.summary_row(f"p{i}", lbl, c, None, seed) for i, (c, lbl) in enumerate(parts)
            ]
            rows.append(report.summary_row("pooled", "All", total, None, seed))
            pooled = {"rows": rows, "distribution": report.distribution_checks(total)}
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
