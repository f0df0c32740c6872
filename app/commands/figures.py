"""`stridelab figures noise|runner`: the paper's figures from our generators, clips and runners."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.commands import lazy_handler
from app.commands.table import DEFAULT_CLIPS_DIR, REPO

DEFAULT_OUT = REPO / "docs" / "figures"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("figures", help="draw the paper's figures as PNG files")
    figures = parser.add_subparsers(dest="figure", metavar="FIGURE")
    figures.required = True

    noise = figures.add_parser(
        "noise",
        help="Fig. 1 (white and sinusoidal noise) and Fig. 2 (in-phase noise on a shoulder)",
    )
    noise.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="output folder (default: %(default)s)"
    )
    noise.add_argument(
        "--clip",
        type=Path,
        default=DEFAULT_CLIPS_DIR / "09_01.bvh",
        help="the clip whose shoulder trajectory Fig. 2 uses (default: %(default)s)",
    )
    noise.add_argument(
        "--runner",
        choices=("male", "female"),
        default=None,
        help="draw Fig. 2 from this simulated runner's unperturbed run instead of --clip",
    )
    noise.add_argument(
        "--seed", type=int, default=1, help="noise (and simulation) seed (default: 1)"
    )
    noise.add_argument(
        "--amplitude-pct",
        type=float,
        default=30.0,
        help="Fig. 2's amplitude, %% of the reference DOF's nominal range (default: 30)",
    )
    noise.set_defaults(handler=lazy_handler("research.noise_figures"))

    runner = figures.add_parser("runner", help="a simulated runner's figures")
    runner.add_argument("--runner", required=True, choices=("male", "female"))
    runner.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="output folder (default: %(default)s)"
    )
    runner.set_defaults(handler=lazy_handler("research.runner_figures"))
