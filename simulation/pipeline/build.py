"""The precompute: one stimulus set (N levels of one source, noise type, injection and seed)
rendered to H.264 with its manifest, on a local process pool or a Dask cluster, cached by set id.

Flow: resolve the source to its unperturbed motion at video rate (a looped clip, or a simulated run)
-> scale table and in-phase knot phases from that motion -> the set's maximum -> one task per level
(motion with noise, trajectory .npz, frames, H.264, poster, geometric checks) -> per-level checks
against level 0, figures, manifest -> the temporary folder renamed to `OUT/<set_id>`.

Every level draws the same unit noise signals (common random numbers): level k's perturbation is
`amplitude(k) * scale[dof] * signal(x)`, so levels differ only in that factor. Tasks are pure
functions of a picklable `LevelTask`, so the pool's size (and Dask) never changes the result.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import tempfile
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from simulation.core.amplitude import fraction_of_maximum, level_amplitude_rad, pct_of_nominal
from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.core.manifest import (
    SCHEMA,
    CatchClip,
    Level,
    LevelChecks,
    Manifest,
    ManifestError,
    jsonable,
    set_id_of,
    sha256_file,
    verify_set,
    write_manifest,
)
from simulation.core.motion import Motion
from simulation.core.paths import mocap_dir
from simulation.core.request import PrecomputeError, Progress, SetRequest
from simulation.mocap.variability import deviation_model, folder_digest
from simulation.noise.injection import NoiseSetup
from simulation.noise.injection import noise_setup as injection_noise_setup
from simulation.noise.scaling import ScaleTable
from simulation.noise.signals import NoiseSpec
from simulation.pipeline.catch import catch_plan
from simulation.pipeline.code_hash import code_sha256, library_versions
from simulation.pipeline.figures import arm_dofs_figure, checks_detail
from simulation.pipeline.levels import LevelTask, level_checks, run_levels
from simulation.pipeline.maximum import (
    find_maximum,
    kinematic_maximum,
    maximum_inputs,
    set_run_survives,
)
from simulation.pipeline.padding import pad_files
from simulation.pipeline.render import fixed_camera, load_render_settings
from simulation.pipeline.sources import Source, resolve_source, source_id_inputs


def noise_spec(request: SetRequest) -> NoiseSpec:
    """The set's NoiseSpec: its type and seed on the default arm DOFs (the paper's)."""
    try:
        return NoiseSpec(type=request.noise, dofs=ARM_NOISE_DOFS, seed=request.seed)
    except ValueError as exc:
        raise PrecomputeError(f"noise: {exc}") from None


def noise_setup(request: SetRequest, nominal: Motion) -> tuple[NoiseSetup, ScaleTable]:
    """The noise of the set from its unperturbed motion (`simulation.noise.injection`)."""
    spec = noise_spec(request)
    try:
        model = deviation_model(mocap_dir()) if spec.type == "data_driven" else None
        return injection_noise_setup(spec, nominal, request.duration_s, data_model=model)
    except ValueError as exc:
        raise PrecomputeError(f"noise: {exc}") from None


# ----------------------------------------------------------------------------------------------
# The set


def noise_manifest(request: SetRequest, noise: NoiseSetup, units_per_rad: float | None = None
                   ) -> dict[str, Any]:
    """The manifest's `noise` section: the spec's own, the injection, and for torque the units."""
    # The in-phase knots' phases (each DOF's maximum and minimum in the set's unperturbed motion)
    # are recorded where the spec's types use them.
    section = {**noise.spec.to_manifest(noise.knot_phases), "injection": request.injection}
    if noise.data_model is not None:
        section["parameters"] = {**section["parameters"],
                                 "data_model": noise.data_model.to_manifest()}
    if request.injection == "torque":
        parameters = dict(section["parameters"])
        parameters["torque_units"] = "N m peak-to-peak = amplitude_rad_p2p x gain"
        if units_per_rad is not None:
            parameters["gain_nm_per_rad"] = units_per_rad
        section["parameters"] = parameters
    return section


def set_inputs(request: SetRequest, source_inputs: dict[str, Any], noise_spec: Any,
               maximum: dict[str, Any], render_manifest: dict[str, Any]) -> dict[str, Any]:
    """Every input of the set id (never the number of workers, Dask or quiet). Nothing here
    needs the motion, so a complete set is found before any simulation or limit search."""
    inputs = {
        "schema": SCHEMA,
        "source": source_inputs,
        "noise": {**noise_spec.to_manifest(), "injection": request.injection},
        "levels": request.levels,
        "maximum": jsonable(maximum),
        "video": {"fps": request.fps, "duration_s": float(request.duration_s),
                  "width": request.width, "height": request.height},
        "render": render_manifest,
        "code_sha256": code_sha256(),
        "versions": library_versions(),
    }
    if request.catch:
        inputs["catch"] = True  # only then: the ids of sets without a catch clip stay as they were
    if request.pad_to_same_size:
        inputs["pad_to_same_size"] = True  # likewise
    if request.noise == "data_driven":
        inputs["noise"]["data_source_sha256"] = folder_digest(mocap_dir())
    return inputs


def _check_out_dir(out: Path) -> None:
    """Fail before any work when `out` cannot be made or written (nothing is created here)."""
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise PrecomputeError(f"out: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise PrecomputeError(f"out: cannot write to {probe} (permission denied)")


def build_set(request: SetRequest, out: Path, *, workers: int | None = None,
              dask: Any = None, progress: Progress | None = None,
              source: Source | None = None) -> Path:
    """Build (or reuse) the set of `request` under `out`; returns `out/<set_id>`.

    `workers`: local processes (default: the number of cores); `dask`: a scheduler address or a
    `distributed.Client`. `source` replaces the request's clip or runner (tests, new bodies)."""
    request = request.validated() if source is None else validated_prepared(request)
    out = Path(out)
    _check_out_dir(out)
    timings: dict[str, float] = {}
    wall = time.perf_counter()
    settings = load_render_settings(view=request.view, style=request.style,
                                    control=request.control)
    render_manifest = settings.to_manifest()

    inputs = set_inputs(request, source.id_inputs if source else source_id_inputs(request),
                        noise_spec(request), maximum_inputs(request), render_manifest)
    set_id = set_id_of(inputs)
    final = out / set_id
    if _complete(final):
        return final
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PrecomputeError(f"out: cannot write to {out} ({exc.strerror or exc})") from None
    with SetLock(out / f".{set_id}.lock"):
        # Whoever held the lock before us may have just finished this very set.
        if _complete(final):
            return final
        # Holding the lock, no one else is building this set: temporary folders of it are
        # leftovers of a run that was killed outright.
        for stale in out.glob(f".{set_id}-*"):
            shutil.rmtree(stale, ignore_errors=True)
        return _build_new(request, out, set_id, inputs, settings, render_manifest, timings,
                          wall, workers=workers, dask=dask, progress=progress, source=source)


def _complete(folder: Path) -> bool:
    if not folder.is_dir():
        return False
    try:
        verify_set(folder)
        return True
    except ManifestError:
        return False  # damaged or stale: rebuilt and swapped in whole


class SetLock:
    """An exclusive lock file per set id: two processes asked for the same set build it once.
    The holder removes the file on release; a waiter that then wakes on the removed file tries
    again on the path's current file, so the lock stays exclusive and leaves nothing behind."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._handle: Any = None

    def __enter__(self) -> SetLock:
        while True:
            handle = self.path.open("a")
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                if os.stat(self.path).st_ino == os.fstat(handle.fileno()).st_ino:
                    self._handle = handle
                    return self
            except FileNotFoundError:
                pass
            handle.close()

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        fcntl.flock(self._handle, fcntl.LOCK_UN)
        self._handle.close()


def _build_new(request: SetRequest, out: Path, set_id: str, inputs: dict[str, Any],
               settings: Any, render_manifest: dict[str, Any], timings: dict[str, float],
               wall: float, *, workers: int | None, dask: Any, progress: Progress | None,
               source: Source | None) -> Path:
    """The set built in a temporary folder and renamed to `out/<set_id>` when complete."""
    final = out / set_id
    start = time.perf_counter()
    if progress:
        progress("motion", 0, request.levels)
    src = source or resolve_source(request)
    if src.nominal.n_frames != request.n_frames:
        raise PrecomputeError(
            f"source: its motion has {src.nominal.n_frames} frames, expected {request.n_frames}")
    noise, table = noise_setup(request, src.noise_motion)
    timings["source"] = time.perf_counter() - start
    maximum, stability, timings["limit search"], units_per_rad = find_maximum(
        request, table, progress, kinematic=lambda: kinematic_maximum(src, noise),
        survives=set_run_survives(request, src, noise) if src.runner is not None else None)
    try:
        work = Path(tempfile.mkdtemp(prefix=f".{set_id}-", dir=out))
    except OSError as exc:
        raise PrecomputeError(f"out: cannot write to {out} ({exc.strerror or exc})") from None
    work.chmod(0o755)  # mkdtemp makes it private; the web server may run as another user
    try:
        amplitudes = [level_amplitude_rad(k, request.levels, maximum["rad_p2p"])
                      for k in range(request.levels)]
        # Torque noise is applied in N m: the rad(-equivalent) amplitude times the servo gain.
        tasks = [LevelTask(level=k, amplitude=float(a) * units_per_rad, request=request,
                           nominal=src.nominal,
                           body_xml=src.body_xml, noise=noise, render_raw=render_manifest,
                           folder=str(work), runner=src.runner, sim_seed=src.sim_seed)
                 for k, a in enumerate(amplitudes)]
        catch = None
        if request.catch:
            start = time.perf_counter()
            catch = catch_plan(request, src, noise, float(maximum["rad_p2p"]), units_per_rad)
            timings["catch search"] = time.perf_counter() - start
            tasks.append(replace(tasks[-1], level=request.levels, catch=True,
                                 amplitude=catch.amplitude_rad * units_per_rad))
        start = time.perf_counter()
        results = run_levels(tasks, workers=workers, dask=dask, progress=progress)
        timings["levels_wall"] = time.perf_counter() - start
        results.sort(key=lambda r: r.level)
        for result in results:
            for name, data in result.payload.items():
                (work / name).write_bytes(data)
        padded: dict[str, int] = {}
        if request.pad_to_same_size:
            padded["padded_video_bytes"] = pad_files([work / r.files["video"] for r in results])
            padded["padded_poster_bytes"] = pad_files([work / r.files["poster"] for r in results])
        # CPU-side seconds inside the level tasks, summed over the workers (levels_wall is the
        # wall time of them all together).
        for stage in ("motion", "rendering", "encoding"):
            timings[f"{stage}_summed_over_workers"] = sum(r.timings_s.get(stage, 0.0)
                                                          for r in results)

        all_motions = [Motion.load_npz(work / r.files["trajectory"]) for r in results]
        all_checks = level_checks(all_motions, tuple(noise.spec.dofs))
        n = request.levels
        motions, checks = all_motions[:n], all_checks[:n]
        start = time.perf_counter()
        figures = arm_dofs_figure(work, motions, noise, table, amplitudes)
        figures.append(checks_detail(work, results[:n], checks))
        timings["figures"] = time.perf_counter() - start
        ref = float(table.reference_p2p_rad)
        levels = []
        for k, result in enumerate(results[:n]):
            files = result.files
            levels.append(Level(
                level=k, amplitude_rad_p2p=float(amplitudes[k]),
                amplitude_pct_p2p=float(pct_of_nominal(amplitudes[k], ref)),
                fraction_of_maximum=float(fraction_of_maximum(k, request.levels)),
                fell=result.fell,
                checks=LevelChecks(**checks[k], foot_skate_cm=result.foot_skate_cm,
                                   penetration=result.penetration,
                                   foot_depth_p95_cm=result.foot_depth_p95_cm),
                video=files["video"], video_sha256=sha256_file(work / files["video"]),
                poster=files["poster"], poster_sha256=sha256_file(work / files["poster"]),
                trajectory=files["trajectory"],
                trajectory_sha256=sha256_file(work / files["trajectory"]),
            ))
        catch_clip = None
        if catch is not None:
            result, files = results[n], results[n].files
            catch_clip = CatchClip(
                amplitude_rad_p2p=float(catch.amplitude_rad),
                amplitude_pct_p2p=float(pct_of_nominal(catch.amplitude_rad, ref)),
                fell=result.fell, why=catch.why,
                checks=LevelChecks(**all_checks[n], foot_skate_cm=result.foot_skate_cm,
                                   penetration=result.penetration,
                                   foot_depth_p95_cm=result.foot_depth_p95_cm),
                video=files["video"], video_sha256=sha256_file(work / files["video"]),
                poster=files["poster"], poster_sha256=sha256_file(work / files["poster"]),
                trajectory=files["trajectory"],
                trajectory_sha256=sha256_file(work / files["trajectory"]),
            )
        timings["total"] = time.perf_counter() - wall
        manifest = Manifest(
            set_id=set_id,
            title=request.title or _title(request, src),
            created_at=datetime.now(UTC).isoformat(timespec="seconds"),
            source=src.manifest,
            noise=noise_manifest(request, noise, units_per_rad),
            scaling=table.to_manifest(),
            stability=stability,
            maximum=maximum,
            levels=levels,
            catch=catch_clip,
            video={"fps": request.fps, "duration_s": float(request.duration_s),
                   "width": request.width, "height": request.height, "codec": "h264",
                   "crf": int(settings.encode["crf"]),
                   "render": _with_fixed_camera(render_manifest, settings, src.nominal, request),
                   **padded},
            figures=figures,
            versions=inputs["versions"],
            code_sha256=inputs["code_sha256"],
            timings_s={k: round(v, 3) for k, v in timings.items()},
        )
        write_manifest(work, manifest)
        verify_set_at(work, set_id)
        _swap_in(work, final)
        return final
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise


def _with_fixed_camera(render_manifest: dict[str, Any], settings: Any, nominal: Motion,
                       request: SetRequest) -> dict[str, Any]:
    """The manifest's render section; for the fixed view, with where its camera stood (every
    level's, from the unperturbed motion)."""
    if settings.view != "fixed":
        return render_manifest
    lookat, distance = fixed_camera(nominal.root_pos_m, settings, width=request.width,
                                    height=request.height)
    camera = {**render_manifest["camera"],
              "fixed": {"lookat_m": [round(v, 4) for v in lookat],
                        "distance_m": round(distance, 4)}}
    return {**render_manifest, "camera": camera}


def validated_prepared(request: SetRequest) -> SetRequest:
    """A prepared source stands in for the clip: validate the rest as for a clip. It has no clip
    skeleton for the kinematic criterion, so without a limit it takes the paper's ratio."""
    marker = Path(__file__)
    limit = "paper-ratio" if request.limit is None else request.limit
    checked = replace(request, mocap=marker, runner=None, limit=limit).validated()
    return replace(checked, mocap=None)


def verify_set_at(work: Path, set_id: str) -> None:
    """verify_set on a folder whose name is not yet the set id."""
    probe = work.parent / f".verify-{set_id}-{os.getpid()}"
    probe.mkdir()
    try:
        link = probe / set_id
        link.symlink_to(work.resolve(), target_is_directory=True)
        verify_set(link)
    finally:
        shutil.rmtree(probe, ignore_errors=True)


def _swap_in(work: Path, final: Path) -> None:
    """Rename the finished folder into place; a damaged old copy is moved aside first."""
    if final.exists():
        stale = final.with_name(f".stale-{final.name}-{os.getpid()}")
        final.rename(stale)
        work.rename(final)
        shutil.rmtree(stale, ignore_errors=True)
    else:
        try:
            work.rename(final)
        except OSError:
            # Another process finished the same set first: theirs is equally valid.
            if not final.is_dir():
                raise
            shutil.rmtree(work, ignore_errors=True)


def _title(request: SetRequest, source: Source) -> str:
    what = (f"runner {request.runner}" if request.runner else
            f"clip {source.manifest.get('clip')} on body {request.body}")
    return (f"{what}, {request.noise} ({request.injection}), seed {request.seed}, "
            f"{request.levels} levels")


# ----------------------------------------------------------------------------------------------
# A small real set for other suites (the browser test plays one of its videos)


