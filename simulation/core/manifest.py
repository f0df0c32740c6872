"""The stimulus-set manifest (`manifest.json`, schema `stridelab.stimulus-set/1`).

This is the contract between the precompute (which writes it) and the app (which imports it).
It is pure pydantic and never imports MuJoCo, so the web tier can depend on it alone.
Paths inside are relative to the set's folder; every file is listed with its sha256.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path, PurePosixPath
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

SCHEMA = "stridelab.stimulus-set/1"
MANIFEST_NAME = "manifest.json"
MAX_MANIFEST_BYTES = 4 * 1024 * 1024

NoiseType = Literal["white", "sinusoidal", "in_phase_sine", "in_phase_triangle", "data_driven"]
Injection = Literal["sensor", "torque", "kinematic"]

_SET_ID = re.compile(r"^[0-9a-f]{16}$")
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


class ManifestError(ValueError):
    """A manifest or set folder that cannot be used; the message names the file or field."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _relative_path(value: str) -> str:
    """A path inside the set folder: relative, POSIX, no `..`, no empty parts."""
    path = PurePosixPath(value)
    if (
        not value
        or path.is_absolute()
        or "\\" in value
        or any(part in ("..", ".", "") for part in value.split("/"))
    ):
        raise ValueError(f"path {value!r} must be relative and stay inside the set folder")
    return value


class LoopInfo(_Strict):
    cycle_s: float = Field(gt=0)
    seam: dict[str, Any] = Field(default_factory=dict)


class SimulationSource(_Strict):
    kind: Literal["simulation"]
    runner: str
    params_sha256: str
    timestep_s: float = Field(gt=0)
    warmup_s: float = Field(ge=0)
    command_speed_m_s: float | None = None


class MocapSource(_Strict):
    kind: Literal["mocap"]
    clip: str
    clip_sha256: str
    body: str
    loop: LoopInfo


class NoiseInfo(_Strict):
    type: NoiseType
    injection: Injection
    dofs: list[str] = Field(min_length=1)
    resample_hz: float | None = Field(default=None, gt=0)
    seed: int = Field(ge=0)
    parameters: dict[str, Any] = Field(default_factory=dict)


class ScalingInfo(_Strict):
    reference_dof: str
    nominal_p2p_rad: dict[str, float]
    scale: dict[str, float]

    @model_validator(mode="after")
    def _reference_has_scale_one(self) -> ScalingInfo:
        if self.reference_dof not in self.scale:
            raise ValueError(f"reference_dof {self.reference_dof!r} has no scale")
        if abs(self.scale[self.reference_dof] - 1.0) > 1e-9:
            raise ValueError("the reference DOF's scale must be exactly 1.0")
        return self


class MaximumInfo(_Strict):
    rad_p2p: float = Field(ge=0)
    pct_p2p: float = Field(ge=0)
    how: str


class StabilityInfo(_Strict):
    limit_rad_p2p: float | None = Field(default=None, ge=0)
    limit_pct_p2p: float | None = Field(default=None, ge=0)
    limit_above_grid: bool = False
    kinematic_bound_rad_p2p: float | None = Field(default=None, ge=0)
    horizon_s: float = Field(default=10.0, gt=0)
    seeds: list[int] = Field(default_factory=list)
    criterion: str = ""
    method: str = ""
    # The limit search's survival curve (every amplitude simulated, ascending): rad p2p on the
    # reference DOF (rad-equivalent, tau / k, for torque injection) and the seeds surviving there.
    curve_amplitudes_rad: list[float] = Field(default_factory=list)
    curve_survivors: list[int] = Field(default_factory=list)
    # The criterion as a share of the seeds that must survive (0.9 for "9 of 10").
    criterion_fraction: float | None = Field(default=None, ge=0, le=1)
    # A survival-curve limit (limits schema 2): its monotone fit at the curve's amplitudes, its
    # bootstrap 95% CI (rad p2p) and status; empty for a bisection limit (schema 1).
    curve_fit: list[float] = Field(default_factory=list)
    limit_ci95_rad_p2p: list[float] = Field(default_factory=list)
    limit_status: str = ""

    @model_validator(mode="after")
    def _curve_consistent(self) -> StabilityInfo:
        amps, surv = self.curve_amplitudes_rad, self.curve_survivors
        if len(amps) != len(surv):
            raise ValueError(
                f"curve_survivors has {len(surv)} entries but curve_amplitudes_rad has "
                f"{len(amps)}: they must be the same length")
        if any(not (a >= 0 and a < float("inf")) for a in amps):
            raise ValueError("curve_amplitudes_rad must be finite and >= 0")
        if any(b < a for a, b in zip(amps, amps[1:], strict=False)):
            raise ValueError("curve_amplitudes_rad must be ascending")
        if any(n < 0 for n in surv):
            raise ValueError("curve_survivors must be >= 0")
        if surv and not self.seeds:
            raise ValueError("curve_survivors needs the seeds it counts (seeds is empty)")
        if any(n > len(self.seeds) for n in surv):
            raise ValueError(
                f"curve_survivors must be at most the number of seeds ({len(self.seeds)})")
        return self


class LevelChecks(_Strict):
    rms_arm_deviation_rad: float = Field(ge=0)
    speed_m_s: float
    foot_skate_cm: float = Field(ge=0)
    penetration: bool
    # The drawn feet's depth below the floor: 95th percentile over the frames in which a foot
    # touches it (cm). None in sets built before the check existed.
    foot_depth_p95_cm: float | None = Field(default=None, ge=0)


class _Clip(_Strict):
    """What a level and the catch clip share: amplitude, outcome, checks and their three files
    (paths inside the set folder, each with its sha256)."""

    amplitude_rad_p2p: float = Field(ge=0)
    amplitude_pct_p2p: float = Field(ge=0)
    fell: bool = False
    checks: LevelChecks
    video: str
    video_sha256: str
    poster: str
    poster_sha256: str
    trajectory: str
    trajectory_sha256: str

    @field_validator("video", "poster", "trajectory")
    @classmethod
    def _inside(cls, value: str) -> str:
        return _relative_path(value)

    @field_validator("video_sha256", "poster_sha256", "trajectory_sha256")
    @classmethod
    def _is_sha256(cls, value: str) -> str:
        if not _SHA256.match(value):
            raise ValueError("must be 64 lowercase hex digits")
        return value

    def file_entries(self) -> list[FileEntry]:
        return [FileEntry(path=self.video, sha256=self.video_sha256),
                FileEntry(path=self.poster, sha256=self.poster_sha256),
                FileEntry(path=self.trajectory, sha256=self.trajectory_sha256)]


class Level(_Clip):
    level: int = Field(ge=0)
    fraction_of_maximum: float = Field(ge=0, le=1)


class CatchClip(_Clip):
    """The set's catch clip (`--catch`): a known-unnatural motion beside the levels."""

    why: str


class VideoInfo(_Strict):
    fps: int = Field(gt=0)
    duration_s: float = Field(gt=0)
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    codec: str = "h264"
    crf: int = 20
    render: dict[str, Any] = Field(default_factory=dict)
    # `--pad-to-same-size`: every video, and every poster, of the set is this many bytes, so a
    # download's size does not rank the levels (`simulation.pipeline.padding`). None: unpadded.
    padded_video_bytes: int | None = Field(default=None, gt=0)
    padded_poster_bytes: int | None = Field(default=None, gt=0)

    @model_validator(mode="after")
    def _even(self) -> VideoInfo:
        if self.width % 2 or self.height % 2:
            raise ValueError("width and height must be even for yuv420p")
        return self


class FileEntry(_Strict):
    path: str
    sha256: str

    @field_validator("path")
    @classmethod
    def _inside(cls, value: str) -> str:
        return _relative_path(value)


class Manifest(_Strict):
    schema_: Literal["stridelab.stimulus-set/1"] = Field(alias="schema", default=SCHEMA)
    set_id: str
    title: str = ""
    created_at: str = ""
    source: SimulationSource | MocapSource = Field(discriminator="kind")
    noise: NoiseInfo
    scaling: ScalingInfo
    stability: StabilityInfo | None = None
    maximum: MaximumInfo
    levels: list[Level] = Field(min_length=2)
    catch: CatchClip | None = None
    video: VideoInfo
    figures: list[FileEntry] = Field(default_factory=list)
    versions: dict[str, str]
    code_sha256: str
    timings_s: dict[str, float] = Field(default_factory=dict)

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @field_validator("set_id")
    @classmethod
    def _set_id(cls, value: str) -> str:
        if not _SET_ID.match(value):
            raise ValueError("set_id must be 16 lowercase hex digits")
        return value

    @model_validator(mode="after")
    def _levels_consistent(self) -> Manifest:
        numbers = [lv.level for lv in self.levels]
        if numbers != list(range(len(numbers))):
            raise ValueError("levels must be numbered 0..N-1 in order")
        n = len(self.levels)
        for lv in self.levels:
            expected = lv.level / (n - 1)
            if abs(lv.fraction_of_maximum - expected) > 1e-6:
                raise ValueError(
                    f"level {lv.level}: fraction_of_maximum {lv.fraction_of_maximum} "
                    f"is not level / (N - 1) = {expected:.6f}"
                )
        if self.levels[0].amplitude_rad_p2p != 0.0:
            raise ValueError("level 0 must be the unperturbed run (amplitude 0)")
        if self.source.kind == "simulation" and self.stability is None:
            raise ValueError("a simulated runner's set needs its stability section")
        return self

    @property
    def n_levels(self) -> int:
        return len(self.levels)

    def files(self) -> list[FileEntry]:
        """Every file the set consists of (besides the manifest), with its expected sha256."""
        entries: list[FileEntry] = []
        for lv in self.levels:
            entries += lv.file_entries()
        if self.catch is not None:
            entries += self.catch.file_entries()
        entries.extend(self.figures)
        return entries

    def to_json(self) -> str:
        data = self.model_dump(mode="json", by_alias=True)
        if data.get("catch") is None:
            data.pop("catch", None)  # a set without a catch clip reads as before the field
        for key in ("padded_video_bytes", "padded_poster_bytes"):
            if data["video"].get(key) is None:
                data["video"].pop(key, None)  # likewise an unpadded set
        return json.dumps(data, indent=2, sort_keys=True) + "\n"


def sha256_file(path: Path, chunk_bytes: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        while chunk := handle.read(chunk_bytes):
            digest.update(chunk)
    return digest.hexdigest()


def canonical_json(value: Any) -> str:
    """The canonical JSON used for set ids: sorted keys, no whitespace, no NaN."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def set_id_of(inputs: dict[str, Any]) -> str:
    """First 16 hex digits of the sha256 of the canonical JSON of every input."""
    return hashlib.sha256(canonical_json(inputs).encode()).hexdigest()[:16]


def _describe(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors()[:5]:
        where = ".".join(str(p) for p in err["loc"]) or "(top level)"
        parts.append(f"{where}: {err['msg']}")
    return "; ".join(parts)


def parse_manifest(text: str | bytes, where: str = MANIFEST_NAME) -> Manifest:
    """Parse and validate a manifest; raise ManifestError naming the file and field."""
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ManifestError(f"{where}: must be a JSON object")
    if data.get("schema") != SCHEMA:
        raise ManifestError(f"{where}: schema must be {SCHEMA!r}, got {data.get('schema')!r}")
    try:
        return Manifest.model_validate(data)
    except ValidationError as exc:
        raise ManifestError(f"{where}: {_describe(exc)}") from None


def read_manifest(folder: Path) -> Manifest:
    path = folder / MANIFEST_NAME
    if not path.is_file():
        raise ManifestError(f"{path}: no manifest.json in the set folder")
    if path.stat().st_size > MAX_MANIFEST_BYTES:
        raise ManifestError(f"{path}: larger than {MAX_MANIFEST_BYTES} bytes")
    return parse_manifest(path.read_bytes(), where=str(path))


def verify_set(folder: Path) -> Manifest:
    """Read a set folder's manifest and check every file's sha256; raise ManifestError naming the
    first missing or altered file."""
    manifest = read_manifest(folder)
    if folder.name != manifest.set_id:
        raise ManifestError(
            f"{folder}: folder name does not match set_id {manifest.set_id!r} in its manifest"
        )
    root = folder.resolve()
    for entry in manifest.files():
        path = (folder / entry.path).resolve()
        if root not in path.parents:
            raise ManifestError(f"{entry.path}: escapes the set folder")
        if not path.is_file():
            raise ManifestError(f"{folder / entry.path}: file listed in the manifest is missing")
        actual = sha256_file(path)
        if actual != entry.sha256:
            raise ManifestError(
                f"{folder / entry.path}: sha256 {actual[:12]}... does not match the manifest's "
                f"{entry.sha256[:12]}... (file altered or truncated)"
            )
    return manifest


def write_manifest(folder: Path, manifest: Manifest) -> Path:
    path = folder / MANIFEST_NAME
    path.write_text(manifest.to_json())
    return path


def jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=lambda o: o.item() if hasattr(o, "item") else
                                 str(o)))
