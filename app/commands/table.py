"""`stridelab table scaling|mocap`: the paper's tables measured on our runners and clips."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.commands import lazy_handler
from simulation.core.paths import mocap_dir

REPO = Path(__file__).resolve().parents[2]
DEFAULT_CLIPS_DIR = mocap_dir()


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("table", help="print the paper's tables measured on our data")
    tables = parser.add_subparsers(dest="table", metavar="TABLE")
    tables.required = True

    scaling = tables.add_parser(
        "scaling",
        help="the scale table (paper Table 1) of every runner and clip, beside the paper's",
    )
    scaling.add_argument(
        "--clips",
        type=Path,
        default=DEFAULT_CLIPS_DIR,
        help="folder of .bvh clips (default: %(default)s)",
    )
    scaling.add_argument(
        "--runner",
        dest="runners",
        action="append",
        choices=("male", "female"),
        help="only this simulated runner (repeatable; default: both)",
    )
    scaling.add_argument("--no-runners", action="store_true", help="skip the simulated runners")
    scaling.add_argument("--no-clips", action="store_true", help="skip the clips")
    scaling.add_argument(
        "--duration-s", type=float, default=10.0, help="unperturbed run length (default: 10)"
    )
    scaling.add_argument(
        "--fps", type=float, default=30.0, help="rate the ranges are sampled at (default: 30)"
    )
    scaling.add_argument(
        "--seed", type=int, default=0, help="the runners' simulation seed (default: 0)"
    )
    scaling.add_argument("--json", action="store_true", help="print JSON instead of a table")
    scaling.set_defaults(handler=lazy_handler("research.scaling_report"))

    mocap = tables.add_parser("mocap", help="the motion-capture clips' report")
    mocap.add_argument(
        "--clips",
        type=Path,
        default=DEFAULT_CLIPS_DIR,
        help="folder of .bvh clips (default: %(default)s)",
    )
    mocap.add_argument(
        "--leg-length-m",
        type=float,
        default=None,
        help="the subject's leg length that sets the clips' scale (default: CMU subject 09's)",
    )
    mocap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    mocap.set_defaults(handler=lazy_handler("research.mocap_report"))
