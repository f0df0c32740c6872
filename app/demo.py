"""`make demo`: a migrated SQLite database, a real stimulus set, an open demo experiment over it
and an admin account, ready to serve. Each step reuses what a previous run left."""

from __future__ import annotations

import os
import secrets
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.auth import create_admin
from app.config import Settings
from app.db import make_engine, make_sessionmaker, session_scope
from app.experiments import (
    ConditionInput,
    ExperimentInput,
    add_condition,
    create_experiment,
    get_experiment,
    open_experiment,
)
from app.migrate import upgrade
from app.models import AdminUser, StimulusSet
from app.stimuli.service import SetImportError, import_tree
from simulation.core.limits import LimitsError, read_limits
from simulation.core.manifest import sha256_file
from simulation.core.paths import mocap_dir, params_path

DEMO_SLUG = "demo"
DEMO_ADMIN = "admin"
DEFAULT_CLIP = mocap_dir() / "09_01.bvh"

CONSENT_TEXT = (
    "This is a demonstration of stridelab. You will watch short animations of a running figure and "
    "choose the one whose motion looks most natural. It takes about five minutes. We store which "
    "videos you play and your choice, with no personal information beyond the identifiers in your "
    "link. You may stop at any time by closing the page."
)
INSTRUCTIONS_TEXT = (
    "Each numbered video shows the same runner with a different amount of variation in the arms. "
    "Watch any of them, as often as you like and in any order. Then select the one that looks most "
    "natural, add a comment if you wish, and confirm."
)


class DemoError(RuntimeError):
    """The demo cannot be prepared; the message says what to do."""


@dataclass(frozen=True)
class DemoState:
    set_ids: list[str]
    experiment_url: str
    admin_url: str
    admin_password: str | None  # only when the account was created in this run


def default_precompute_args(out_dir: Path) -> list[str]:
    """The default set: the male runner once it is tuned and its limit measured; until then the
    motion-capture clip 09_01 (the paper's motion-capture path)."""
    common = ["--noise", "in_phase_sine", "--seed", "1", "--levels", "10", "--duration", "10",
              "--fps", "30", "--size", "640x480", "--out", str(out_dir)]
    if _male_runner_ready():
        return ["precompute", "--runner", "male", "--injection", "sensor", "--limit", "auto",
                *common]
    if not DEFAULT_CLIP.is_file():
        raise DemoError(
            f"no stimulus set under {out_dir} and no clip to build one from ({DEFAULT_CLIP}): "
            "put a BVH running clip there (CMU subject 09, mocap.cs.cmu.edu) or build a set with "
            "`stridelab precompute` and copy it into the media folder"
        )
    # The paper's ratio (its 0.65 rad maximum on a 1.5 rad swing, about 43 %) applied to the clip's
    # own reference range: the kinematic bound of 09_01 (a hand reaching the torso) lies at 130 %
    # of the swing, far beyond the noise levels the paper's participants chose between.
    return ["precompute", "--mocap", str(DEFAULT_CLIP), "--injection", "kinematic",
            "--limit", "paper-ratio", *common]


# CPU seconds one 10-s 640x480 level costs (rendering, encoding and simulation summed over the
# workers): bench/ladder.py's 41-level build, 1732 s over 41 levels.
CPU_S_PER_LEVEL = 42.0


def build_headline(args: list[str], cpus: int) -> str:
    """What the demo is about to build and about how long it takes on this machine."""
    def value(flag: str, default: str) -> str:
        return args[args.index(flag) + 1] if flag in args else default

    levels = int(value("--levels", "10"))
    duration_s = float(value("--duration", "10"))
    source = (f"the {value('--runner', '')} runner" if "--runner" in args
              else f"clip {Path(value('--mocap', '')).stem}")
    workers = max(1, min(cpus, levels))
    minutes = CPU_S_PER_LEVEL * (duration_s / 10.0) * levels / workers / 60.0
    return (f"building the default stimulus set ({levels} levels of {duration_s:g} s, "
            f"{source}): about {max(1, round(minutes))} min on this machine ({cpus} cores); "
            "it is built once and reused")


def _male_runner_ready() -> bool:
    """The male runner is tuned and its in_phase_sine sensor limit was measured on these params."""
    params = params_path("male")
    if not params.is_file():
        return False
    try:
        entry = read_limits().entry("male", "in_phase_sine", "sensor")
    except LimitsError:
        return False
    return entry is not None and entry.params_sha256 == sha256_file(params)


def _has_sets(media_dir: Path) -> bool:
    return media_dir.is_dir() and any((p / "manifest.json").is_file() for p in media_dir.iterdir())


def prepare_demo(settings: Settings, build_set: Callable[[list[str]], int]) -> DemoState:
    """Migrate, build the default set if none exists (via `build_set(cli_args)`), import, and create
    the demo experiment and admin account."""
    engine = make_engine(settings)
    try:
        upgrade(engine)
        if not _has_sets(settings.media_dir):
            settings.media_dir.mkdir(parents=True, exist_ok=True)
            args = default_precompute_args(settings.media_dir)
            print(build_headline(args, os.cpu_count() or 1), file=sys.stderr, flush=True)
            status = build_set(args)
            if status != 0 or not _has_sets(settings.media_dir):
                raise DemoError("building the default stimulus set failed (see above)")
        factory = make_sessionmaker(engine)
        password: str | None = None
        for session in session_scope(factory):
            try:
                import_tree(session, settings.media_dir, settings.media_dir)
            except SetImportError as exc:
                raise DemoError(f"a set under {settings.media_dir} is broken: {exc}") from None
            admin = session.scalar(select(AdminUser).where(AdminUser.username == DEMO_ADMIN))
            if admin is None:
                password = secrets.token_urlsafe(12)
                admin = create_admin(session, DEMO_ADMIN, password)
            experiment = get_experiment(session, DEMO_SLUG)
            set_ids = _demo_set_ids(session)
            if experiment is None:
                experiment = create_experiment(
                    session,
                    admin,
                    ExperimentInput(
                        title="stridelab demo: which runner looks most natural?",
                        slug=DEMO_SLUG,
                        consent_text=CONSENT_TEXT,
                        instructions_text=INSTRUCTIONS_TEXT,
                        completion_code="DEMO-DONE",
                    ),
                )
                for set_id in set_ids:
                    add_condition(
                        session, admin, experiment,
                        ConditionInput(stimulus_set_id=set_id, label=set_id, target_n=30),
                    )
                open_experiment(session, admin, experiment)
    finally:
        engine.dispose()
    return DemoState(
        set_ids=set_ids,
        experiment_url=f"{settings.base_url}/e/{DEMO_SLUG}",
        admin_url=f"{settings.base_url}/admin/",
        admin_password=password,
    )


def _demo_set_ids(session: Session) -> list[str]:
    return list(session.scalars(select(StimulusSet.id).order_by(StimulusSet.imported_at)))
