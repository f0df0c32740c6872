"""Stimulus sets: importing one (verify the folder against its manifest, then create the rows),
looking sets up and listing them, and a set's survival curve from its manifest.

Importing the same set twice changes nothing. A set whose folder does not match its manifest is
refused with a message naming the file, and nothing is written.
"""

from __future__ import annotations

import hashlib
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import Stimulus, StimulusSet
from simulation.core.manifest import MANIFEST_NAME, Manifest, ManifestError, verify_set

SET_ID_RE = re.compile(r"^[0-9a-f]{16}$")
SET_ORDERS = {
    "imported": StimulusSet.imported_at,
    "newest": StimulusSet.imported_at.desc(),
    "id": StimulusSet.id,
}


class SetImportError(ValueError):
    """A set that cannot be imported; the message names the file or the conflict."""


@dataclass(frozen=True)
class ImportResult:
    set_id: str
    created: bool
    folder: Path


def _manifest_sha256(folder: Path) -> str:
    return hashlib.sha256((folder / MANIFEST_NAME).read_bytes()).hexdigest()


def import_set(session: Session, folder: Path, media_dir: Path) -> ImportResult:
    """Import one set folder. If it lies outside `media_dir` it is copied in (verified again there)
    so the media route serves exactly what was verified."""
    folder = folder.resolve()
    try:
        manifest = verify_set(folder)
    except ManifestError as exc:
        raise SetImportError(str(exc)) from None
    media_dir = media_dir.resolve()
    target = media_dir / manifest.set_id
    if folder != target:
        if target.exists():
            try:
                verify_set(target)
            except ManifestError as exc:
                raise SetImportError(
                    f"{target} already exists but is not a valid copy of this set ({exc}); "
                    "remove it and import again"
                ) from None
        else:
            media_dir.mkdir(parents=True, exist_ok=True)
            staging = media_dir / f".import-{manifest.set_id}"
            shutil.rmtree(staging, ignore_errors=True)
            shutil.copytree(folder, staging)
            staging.rename(target)
    digest = _manifest_sha256(target)
    existing = session.get(StimulusSet, manifest.set_id)
    if existing is not None:
        if existing.manifest_sha256 != digest:
            raise SetImportError(
                f"set {manifest.set_id} is already imported with a different manifest; "
                "a set id names exactly one set"
            )
        return ImportResult(manifest.set_id, created=False, folder=target)
    _create_rows(session, manifest, digest, target)
    session.flush()
    return ImportResult(manifest.set_id, created=True, folder=target)


def _create_rows(session: Session, manifest: Manifest, digest: str, folder: Path) -> None:
    source = manifest.source
    source_name = source.runner if source.kind == "simulation" else source.clip
    ref = manifest.scaling.reference_dof
    row = StimulusSet(
        id=manifest.set_id,
        title=manifest.title or f"{source_name} {manifest.noise.type} seed {manifest.noise.seed}",
        source_kind=source.kind,
        source_name=source_name,
        noise_type=manifest.noise.type,
        injection=manifest.noise.injection,
        seed=manifest.noise.seed,
        n_levels=manifest.n_levels,
        reference_dof=ref,
        reference_nominal_p2p_rad=manifest.scaling.nominal_p2p_rad.get(ref, 0.0),
        maximum_rad_p2p=manifest.maximum.rad_p2p,
        maximum_pct_p2p=manifest.maximum.pct_p2p,
        manifest=manifest.model_dump(mode="json", by_alias=True),
        manifest_sha256=digest,
        folder=str(folder),
    )
    session.add(row)
    for lv in manifest.levels:
        session.add(
            Stimulus(
                set_id=manifest.set_id,
                level=lv.level,
                amplitude_rad_p2p=lv.amplitude_rad_p2p,
                amplitude_pct_p2p=lv.amplitude_pct_p2p,
                fraction_of_maximum=lv.fraction_of_maximum,
                fell=lv.fell,
                video=lv.video,
                video_sha256=lv.video_sha256,
                poster=lv.poster,
                width=manifest.video.width,
                height=manifest.video.height,
                duration_s=manifest.video.duration_s,
            )
        )
    if manifest.catch is not None:
        # The catch clip: offered only in generated catch trials, numbered after the top level.
        c = manifest.catch
        session.add(
            Stimulus(
                set_id=manifest.set_id,
                level=manifest.n_levels,
                is_catch=True,
                amplitude_rad_p2p=c.amplitude_rad_p2p,
                amplitude_pct_p2p=c.amplitude_pct_p2p,
                fraction_of_maximum=1.0,
                fell=c.fell,
                video=c.video,
                video_sha256=c.video_sha256,
                poster=c.poster,
                width=manifest.video.width,
                height=manifest.video.height,
                duration_s=manifest.video.duration_s,
            )
        )


def import_tree(session: Session, root: Path, media_dir: Path) -> list[ImportResult]:
    """Import every set folder directly under `root` (a folder holding manifest.json)."""
    results = []
    for folder in sorted(p for p in root.iterdir() if (p / MANIFEST_NAME).is_file()):
        results.append(import_set(session, folder, media_dir))
    return results


def list_sets(
    session: Session, order: Literal["imported", "newest", "id"] = "imported"
) -> list[StimulusSet]:
    """Every imported set: in import order, newest first, or by id."""
    return list(session.scalars(select(StimulusSet).order_by(SET_ORDERS[order])))


def get_stimulus_set(session: Session, set_id: str) -> StimulusSet | None:
    """The set, or None; a string that cannot be a set id never reaches the database."""
    if not isinstance(set_id, str) or not SET_ID_RE.match(set_id):
        return None
    return session.get(StimulusSet, set_id)
