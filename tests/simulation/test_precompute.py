"""The precompute pipeline on a small synthetic source (and on a real clip where the clip reader
is there): levels, common random numbers, manifest and hashes, caching, atomicity, workers, Dask,
sweeps, limits and the command line."""

from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from app.cli import main as cli_main  # noqa: E402
from simulation.core.manifest import (  # noqa: E402
    ManifestError,
    set_id_of,  # noqa: E402
    verify_set,
)
from simulation.core.motion import Motion  # noqa: E402
from simulation.core.paths import mocap_dir  # noqa: E402
from simulation.core.request import PrecomputeError, SetRequest  # noqa: E402
from simulation.core.vocabulary import NOISE_TYPES  # noqa: E402
from simulation.noise.injection import NoisePerturbation, kinematic_motion, simulation_rng  # noqa: E402
from simulation.pipeline import build as build_module  # noqa: E402
from simulation.pipeline import levels as levels_module  # noqa: E402
from simulation.pipeline import maximum as maximum_module  # noqa: E402
from simulation.pipeline.build import (  # noqa: E402
    SetLock,
    build_set,
    noise_setup,
    noise_spec,
    set_inputs,
    validated_prepared,
)
from simulation.pipeline.encode import probe_video  # noqa: E402
from simulation.pipeline.levels import run_level  # noqa: E402
from simulation.pipeline.maximum import find_maximum, kinematic_maximum, maximum_inputs, read_limit  # noqa: E402
from simulation.pipeline.sources import (  # noqa: E402
    Source,
    prepared_source,
    resolve_source,
    take_frames,
    video_frames,
)
from simulation.pipeline.sweep import SweepError, load_sweep  # noqa: E402
from tests.simulation import _synthetic as syn  # noqa: E402
from tests.support.limits import limits_toml  # noqa: E402

CLIP = mocap_dir() / "09_01.bvh"
# 0.6 s holds one full gait cycle of the synthetic runner (0.45 s): enough for the scale table.
SMALL = {"levels": 3, "duration_s": 0.6, "fps": 30, "width": 160, "height": 120, "limit": 0.4}
N_FRAMES = 18


def _source(duration_s: float = SMALL["duration_s"]) -> Source:
    return prepared_source(syn.motion(duration_s=duration_s), syn.body_spec().to_xml(),
                              name="synthetic")


def _request(**changes) -> SetRequest:
    return replace(SetRequest(noise="in_phase_sine", seed=1, **SMALL), **changes)


def _trajectories(folder: Path) -> list[Motion]:
    manifest = verify_set(folder)
    return [Motion.load_npz(folder / lv.trajectory) for lv in manifest.levels]


@pytest.fixture(scope="module", autouse=True)
def _fixed_code_hash():
    """The other modules of simulation/ change while this suite runs in a shared checkout; a fixed
    code hash keeps the set id stable within the run (test_code_hash covers the real one)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(build_module, "code_sha256", lambda: "c0de" * 16)
        yield


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sets")
    return build_set(_request(), out, workers=1, source=_source())


def test_set_is_complete_and_verifies(built):
    manifest = verify_set(built)
    assert built.name == manifest.set_id
    assert [lv.level for lv in manifest.levels] == [0, 1, 2]
    assert [lv.amplitude_rad_p2p for lv in manifest.levels] == pytest.approx([0.0, 0.2, 0.4])
    assert [lv.fraction_of_maximum for lv in manifest.levels] == pytest.approx([0, 0.5, 1])
    assert manifest.maximum.rad_p2p == pytest.approx(0.4)
    ref = manifest.scaling.nominal_p2p_rad[manifest.scaling.reference_dof]
    assert manifest.levels[2].amplitude_pct_p2p == pytest.approx(100 * 0.4 / ref)
    assert manifest.noise.injection == "kinematic" and manifest.noise.seed == 1
    assert manifest.video.render["lighting"]["shadow_map"] == 1024
    assert manifest.video.width == 160 and manifest.video.fps == 30
    assert {"source", "limit search", "levels_wall", "rendering_summed_over_workers",
            "encoding_summed_over_workers", "figures", "total"} <= set(manifest.timings_s)
    assert [f.path for f in manifest.figures] == ["figures/arm_dofs.png", "figures/checks.json"]
    detail = json.loads((built / "figures" / "checks.json").read_text())
    assert [lv["level"] for lv in detail["levels"]] == [0, 1, 2]
    for lv in manifest.levels:
        info = probe_video(built / lv.video)
        assert info["frames"] == N_FRAMES and info["profile"] == "High" and info["faststart"]
        assert (built / lv.poster).read_bytes()[:2] == b"\xff\xd8"
    assert not list(built.parent.glob(".*")), "no temporary folder is left beside the set"


def test_levels_share_the_draws_and_hold_every_frame(built):
    motions = _trajectories(built)
    manifest = verify_set(built)
    dofs = list(manifest.noise.dofs)
    idx = [motions[0].dof_names.index(d) for d in dofs]
    nominal = syn.motion(duration_s=SMALL["duration_s"])
    np.testing.assert_allclose(motions[0].angles_rad, nominal.angles_rad)
    offsets = [m.angles_rad[:, idx] - motions[0].angles_rad[:, idx] for m in motions]
    assert np.abs(offsets[2]).max() > 0.01
    # Common random numbers: level 1 is level 2 scaled by their amplitudes (0.2 / 0.4).
    np.testing.assert_allclose(offsets[1], offsets[2] * 0.5, atol=1e-12)
    # Only the noise DOFs move.
    others = [i for i, d in enumerate(motions[0].dof_names) if d not in dofs]
    np.testing.assert_allclose(motions[2].angles_rad[:, others], motions[0].angles_rad[:, others])
    for m in motions:
        assert m.n_frames == N_FRAMES
    checks = [lv.checks for lv in manifest.levels]
    assert checks[0].rms_arm_deviation_rad == 0.0
    assert checks[2].rms_arm_deviation_rad == pytest.approx(
        np.sqrt(np.mean(offsets[2] ** 2)))
    assert checks[2].rms_arm_deviation_rad == pytest.approx(2 * checks[1].rms_arm_deviation_rad)
    assert checks[0].speed_m_s == pytest.approx(3.0, rel=1e-6)


def test_a_complete_set_is_reused_and_a_damaged_one_rebuilt(built, tmp_path):
    video = built / "level-01.mp4"
    stamp = video.stat().st_mtime_ns
    again = build_set(_request(), built.parent, workers=1, source=_source())
    assert again == built and video.stat().st_mtime_ns == stamp

    out = tmp_path / "damaged"
    short = {"levels": 2}
    first = build_set(_request(**short), out, workers=1, source=_source())
    (first / "level-01.npz").write_bytes(b"truncated")
    with pytest.raises(ManifestError, match="level-01.npz"):
        verify_set(first)
    rebuilt = build_set(_request(**short), out, workers=1, source=_source())
    assert rebuilt == first
    verify_set(rebuilt)


def test_an_interrupted_run_leaves_no_set(tmp_path, monkeypatch):
    real = run_level

    def fail_on_last(task):
        if task.level == 1:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(levels_module, "run_level", fail_on_last)
    with pytest.raises(KeyboardInterrupt):
        build_set(_request(levels=2), tmp_path, workers=1, source=_source())
    assert list(tmp_path.iterdir()) == []


def test_set_id_follows_the_inputs_not_the_workers(built, tmp_path):
    two = build_set(_request(), tmp_path, workers=2, source=_source())
    assert two.name == built.name
    for a, b in zip(_trajectories(built), _trajectories(two), strict=True):
        np.testing.assert_array_equal(a.angles_rad, b.angles_rad)
        np.testing.assert_array_equal(a.root_pos_m, b.root_pos_m)
    from simulation.pipeline.render import load_render_settings

    src = _source()
    ids = set()
    for changes in ({}, {"seed": 2}, {"noise": "white"}, {"limit": 0.3}, {"width": 192},
                    {"view": "three_quarter"}):
        request = validated_prepared(_request(**changes))
        render = load_render_settings(view=request.view).to_manifest()
        inputs = set_inputs(request, src.id_inputs, noise_spec(request),
                               maximum_inputs(request), render)
        ids.add(set_id_of(inputs))
    assert len(ids) == 6


def test_dask_local_cluster_gives_the_same_set(built, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        # An address, as `--dask ADDRESS` gives it: the precompute connects its own client.
        seen: list[tuple[str, float]] = []
        folder = build_set(_request(), tmp_path, dask=cluster.scheduler_address,
                              source=_source(), progress=lambda s, d, t: seen.append((s, d / t)))
    assert folder.name == built.name
    rendering = [f for s, f in seen if s == "rendering"]
    assert rendering[-1] == 1.0
    # The workers report frames as they go (through a distributed.Queue), not only at the end.
    assert any(0 < f < 1 and f not in (1 / 3, 2 / 3) for f in rendering)
    for a, b in zip(_trajectories(built), _trajectories(folder), strict=True):
        np.testing.assert_array_equal(a.angles_rad, b.angles_rad)


def test_code_hash_covers_sources_params_and_settings(tmp_path):
    from simulation.pipeline.code_hash import code_files, code_sha256

    (tmp_path / "params").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "params" / "male.toml").write_text("k = 1\n")
    (tmp_path / "render.toml").write_text("[camera]\n")
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "a.cpython-311.py").write_text("")
    assert [p.name for p in code_files(tmp_path)] == ["a.py", "male.toml", "render.toml"]
    first = code_sha256(tmp_path)
    (tmp_path / "params" / "male.toml").write_text("k = 2\n")
    second = code_sha256(tmp_path)
    (tmp_path / "a.py").rename(tmp_path / "b.py")
    assert len({first, second, code_sha256(tmp_path)}) == 3
    assert set_inputs.__module__ == "simulation.pipeline.build"


@pytest.mark.parametrize("noise", NOISE_TYPES)
def test_every_noise_type_perturbs_by_common_random_numbers(noise):
    request = validated_prepared(_request(noise=noise))
    nominal = syn.motion(duration_s=2.0)
    setup, table = noise_setup(request, nominal)
    assert table.scale[table.reference_dof] == 1.0
    low = kinematic_motion(nominal, setup, 0.1)
    high = kinematic_motion(nominal, setup, 0.3)
    d_low = low.angles_rad - nominal.angles_rad
    d_high = high.angles_rad - nominal.angles_rad
    assert np.abs(d_high).max() > 0
    np.testing.assert_allclose(d_high, 3 * d_low, atol=1e-12)
    # Each DOF's offset stays within half its scaled peak-to-peak amplitude (data-driven noise:
    # within its model's documented bound, in units of the reference DOF's mean p2p).
    bound = setup.data_model.bound() if setup.data_model is not None else None
    for dof in setup.spec.dofs:
        j = nominal.dof_names.index(dof)
        limit = 0.5 * setup.scale[dof] if bound is None else bound[dof]
        assert np.abs(d_high[:, j]).max() <= 0.3 * limit + 1e-12


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"runner": "bob"}, "runner"),
        ({"noise": "pink"}, "noise"),
        ({"levels": 1}, "levels"),
        ({"fps": 0}, "fps"),
        ({"width": 161}, "size"),
        ({"duration_s": -1.0}, "duration"),
        ({"seed": -3}, "seed"),
        ({"limit": "auto"}, "limit"),
        ({"limit": -0.2}, "limit"),
        ({"injection": "sensor"}, "injection"),
        ({"mocap": None}, "source"),
    ],
)
def test_bad_requests_name_the_parameter(changes, match):
    request = replace(_request(), **{"mocap": CLIP, **changes})
    if "runner" in changes:
        request = replace(request, mocap=None)
    with pytest.raises(PrecomputeError, match=match):
        request.validated()


def test_limits_file_is_read_or_named(tmp_path):
    missing = tmp_path / "limits.toml"
    with pytest.raises(PrecomputeError, match="does not exist"):
        read_limit("male", "in_phase_sine", "sensor", missing)
    missing.write_text(limits_toml("male", "white", "sensor", limit_rad_p2p=0.5))
    with pytest.raises(PrecomputeError, match=r"\[male.in_phase_sine.sensor\]"):
        read_limit("male", "in_phase_sine", "sensor", missing)
    assert read_limit("male", "white", "sensor", missing).limit_rad_p2p == 0.5
    missing.write_text('[male.white.sensor]\nlimit_rad_p2p = 0.5\nstatus = "bracketed"\n')
    with pytest.raises(PrecomputeError, match=r"\[male.white.sensor\] units: Field required"):
        read_limit("male", "white", "sensor", missing)


def test_sweep_is_the_product_of_its_lists(tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        f'clips = ["{CLIP}"]\nrunners = ["male"]\nnoise = ["white", "in_phase_sine"]\n'
        'injections = ["sensor", "torque"]\nseeds = [1, 2, 3]\nlevels = 4\nlimit = 0.5\n'
        'size = "320x240"\n')
    if not CLIP.is_file():
        pytest.skip("the shared clips are not beside the repository")
    requests = load_sweep(sweep)
    # male: 2 noise x 2 injections x 3 seeds; the clip: 2 noise x kinematic x 3 seeds.
    assert len(requests) == 12 + 6
    assert {r.injection for r in requests if r.mocap is not None} == {"kinematic"}
    assert all(r.levels == 4 and r.width == 320 for r in requests)
    sweep.write_text('runners = ["male"]\ncolour = "red"\n')
    with pytest.raises(SweepError, match="colour"):
        load_sweep(sweep)
    sweep.write_text('runners = ["robot"]\n')
    with pytest.raises(SweepError, match="runner"):
        load_sweep(sweep)


def _status(argv: list[str]) -> int:
    """The exit status of the command line (argparse's own errors exit through SystemExit)."""
    try:
        return cli_main(argv)
    except SystemExit as exc:
        return int(exc.code)


@pytest.mark.parametrize(
    "argv",
    [
        ["--runner", "male", "--mocap", str(CLIP)],
        ["--runner", "robot"],
        ["--mocap", "no-such.bvh"],
        ["--mocap", str(CLIP), "--noise", "pink"],
        ["--mocap", str(CLIP), "--levels", "1"],
        ["--mocap", str(CLIP), "--fps", "0"],
        ["--mocap", str(CLIP), "--size", "641x480"],
        ["--mocap", str(CLIP), "--limit", "auto"],
        ["--mocap", str(CLIP), "--workers", "0"],
    ],
)
def test_cli_bad_input_exits_2_and_writes_nothing(argv, tmp_path, capsys):
    out = tmp_path / "out"
    assert _status(["precompute", *argv, "--out", str(out), "--quiet"]) == 2
    assert "error" in capsys.readouterr().err
    assert not out.exists()


def test_cli_bad_sweep_exits_2_and_writes_nothing(tmp_path, capsys):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'clips = ["{CLIP}"]\nnoise = ["white", "pink"]\n')
    out = tmp_path / "out"
    assert _status(["precompute", "--sweep", str(sweep), "--out", str(out)]) == 2
    assert "pink" in capsys.readouterr().err
    assert not out.exists()


def test_cli_unwritable_out_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    if not CLIP.is_file():
        pytest.skip("the shared clips are not beside the repository")
    assert cli_main(["precompute", "--mocap", str(CLIP), "--out", str(blocker / "sets"),
                     "--quiet"]) == 2
    assert "out" in capsys.readouterr().err


@pytest.mark.skipif(not CLIP.is_file(), reason="the shared clips are not beside the repository")
def test_cli_builds_the_browser_suites_test_set(tmp_path, capsys):
    out = tmp_path / "sets"
    argv = ["precompute", "--mocap", str(CLIP), "--noise", "in_phase_sine", "--seed", "1",
            "--levels", "3", "--duration", "1", "--fps", "30", "--size", "160x120",
            "--limit", "0.5", "--workers", "1", "--out", str(out)]
    assert _status(argv) == 0
    captured = capsys.readouterr()
    folder = Path(captured.out.strip())
    # Off a terminal: one overall line per tenth of the build, each with its ETA, rising.
    lines = [ln for ln in captured.err.splitlines() if ln.startswith("precompute [")]
    assert lines and all("ETA" in ln or "done" in ln for ln in lines)
    shares = [int(ln.split("]")[1].split("%")[0]) for ln in lines]
    assert shares == sorted(shares) and len(shares) == len(set(shares)) and shares[-1] == 100
    assert "rendering [" not in captured.err  # no stage bars interleaved
    manifest = verify_set(folder)
    assert manifest.source.kind == "mocap" and manifest.source.clip == "09_01"
    assert manifest.source.loop.cycle_s > 0 and manifest.levels[2].amplitude_rad_p2p == 0.5
    # The same set asked for through the API is found complete and reused.
    again = SetRequest(mocap=CLIP, noise="in_phase_sine", seed=1, levels=3, duration_s=1.0,
                       fps=30, width=160, height=120, limit=0.5)
    assert build_set(again, out, workers=1) == folder
    assert _status([*argv, "--quiet"]) == 0
    assert capsys.readouterr() == ("", "")


class _Run:
    """A stand-in for simulate()'s Trajectory: just what video_frames reads."""

    def __init__(self, motion: Motion) -> None:
        self.motion = motion

    def video_motion(self, fps: float) -> Motion:
        return self.motion


def test_video_frames_keep_duration_x_fps_and_hold_a_fall():
    request = _request(duration_s=0.5)  # 15 frames
    full = syn.motion(duration_s=0.5 + 1 / 30)  # simulate() also records t = duration
    assert full.n_frames == 16
    frames = video_frames(_Run(full), request)
    assert frames.n_frames == 15
    np.testing.assert_array_equal(frames.angles_rad, full.angles_rad[:15])
    fell = replace(_take_first(full, 9), fell=True, fell_at_s=0.3)
    held = video_frames(_Run(fell), request)
    assert held.n_frames == 15 and held.fell
    np.testing.assert_array_equal(held.angles_rad[9:], np.repeat(fell.angles_rad[-1:], 6, 0))
    assert np.all(np.diff(held.times_s) > 0)
    with pytest.raises(PrecomputeError, match="video frames"):
        video_frames(_Run(_take_first(full, 9)), request)


def _take_first(motion: Motion, n: int) -> Motion:
    return take_frames(motion, slice(0, n))


def test_perturbation_is_zero_in_the_warmup_and_scales_with_amplitude():
    request = validated_prepared(_request(noise="in_phase_sine"))
    setup, _ = noise_setup(request, syn.motion(duration_s=2.0))
    small = NoisePerturbation(setup, "sensor", 0.1)
    large = NoisePerturbation(setup, "sensor", 0.4)
    assert small.injection == "sensor" and small.dofs == tuple(setup.spec.dofs)
    np.testing.assert_array_equal(large(-0.5, 0.0), np.zeros(len(large.dofs)))
    for t_s, u in ((0.1, 0.3), (0.77, 1.6), (1.5, 3.2)):
        np.testing.assert_allclose(large(t_s, u), 4 * small(t_s, u), atol=1e-12)
    assert np.abs(large(0.77, 1.6)).max() > 0


def test_a_runner_takes_paper_ratio_and_refuses_the_kinematic_rule():
    runner = SetRequest(runner="male", noise="in_phase_sine", seed=1, levels=3, duration_s=1.0,
                        limit="paper-ratio").validated()  # fmt: skip
    assert runner.limit == "paper-ratio" and runner.injection == "sensor"
    _, table = noise_setup(replace(runner, runner=None, mocap=CLIP),
                           syn.motion(duration_s=1.0))  # fmt: skip
    maximum, stability, search_s, _units = find_maximum(runner, table, None)
    assert maximum["rad_p2p"] == pytest.approx(0.65 / 1.5 * table.reference_p2p_rad)
    assert maximum["how"].startswith("rule paper-ratio") and "stability limit" in maximum["how"]
    assert stability is not None and search_s == 0
    with pytest.raises(PrecomputeError, match="auto, paper-ratio or RAD"):
        SetRequest(runner="male", noise="in_phase_sine", limit="kinematic").validated()


def test_limit_paper_ratio_gets_the_papers_share_of_the_clips_own_range():
    # A prepared source has no clip skeleton for the kinematic rule: without a limit it takes the
    # paper's ratio, the same rule as --limit paper-ratio.
    for limit in ("paper-ratio", None):
        request = validated_prepared(_request(limit=limit))
        assert request.limit == "paper-ratio"
        _, table = noise_setup(request, syn.motion(duration_s=1.0))
        maximum, stability, search_s, units = find_maximum(request, table, None)
        assert maximum["pct_p2p"] == pytest.approx(100 * 0.65 / 1.5)
        assert maximum["rad_p2p"] == pytest.approx(0.65 / 1.5 * table.reference_p2p_rad)
        assert maximum["how"].startswith("rule paper-ratio")
        assert stability is None and search_s == 0 and units == 1
    assert maximum_inputs(request) != maximum_inputs(_request(limit=0.4))
    # a prepared source cannot take the kinematic rule: it says what to give instead
    request = validated_prepared(_request(limit="kinematic"))
    noise, _ = noise_setup(request, syn.motion(duration_s=1.0))
    with pytest.raises(PrecomputeError, match="skeleton"):
        kinematic_maximum(_source(1.0), noise)


@pytest.mark.skipif(not CLIP.is_file(), reason="the shared clips are not beside the repository")
def test_limit_rules_for_clips_are_validated_and_in_the_set_id():
    clip = replace(_request(), mocap=CLIP)
    assert replace(clip, limit=None).validated().limit == "kinematic"  # the clips' default
    assert replace(clip, limit="paper-ratio").validated().limit == "paper-ratio"
    assert replace(clip, limit="0.3").validated().limit == 0.3
    runner = replace(clip, mocap=None, runner="male", injection="sensor")
    for bad, match in ((replace(clip, limit="auto"), "runners"),
                       (replace(clip, limit="steep"), "kinematic or paper-ratio"),
                       (replace(runner, limit="kinematic"), "for clips")):
        with pytest.raises(PrecomputeError, match=match):
            bad.validated()
    ids = {json.dumps(maximum_inputs(replace(clip, limit=rule).validated()), sort_keys=True)
           for rule in ("kinematic", "paper-ratio", 0.4)}
    assert len(ids) == 3


@pytest.mark.skipif(not CLIP.is_file(), reason="the shared clips are not beside the repository")
def test_limit_kinematic_is_the_clips_own_criterion_on_the_sets_draws():
    from simulation.mocap.kinematic_limit import kinematic_limit

    request = replace(_request(), mocap=CLIP, duration_s=1.0, limit="kinematic").validated()
    src = resolve_source(request)
    noise, table = noise_setup(request, src.noise_motion)
    seen = []
    maximum, stability, search_s, units = find_maximum(
        request, table, lambda *a: seen.append(a),
        kinematic=lambda: kinematic_maximum(src, noise))
    direct = kinematic_limit(src.skeleton, src.nominal, noise.signals(), noise.scale)
    assert 0 < maximum["rad_p2p"] == pytest.approx(direct["rad_p2p"])
    assert maximum["how"].startswith("rule kinematic")
    assert direct["criterion"] in ("joint range", "hand in torso")
    assert direct["criterion"] in maximum["how"] and direct["where"] in maximum["how"]
    assert stability is None and units == 1 and search_s > 0
    assert ("limit search", 1, 1) in seen
    # another seed draws other noise, so the criterion binds elsewhere
    other = replace(request, seed=7)
    noise7, _ = noise_setup(other, src.noise_motion)
    assert kinematic_maximum(src, noise7)["rad_p2p"] != pytest.approx(direct["rad_p2p"])


@pytest.mark.skipif(not CLIP.is_file(), reason="the shared clips are not beside the repository")
def test_cli_clip_on_the_male_body_is_retargeted_with_the_kinematic_maximum(tmp_path, capsys):
    """A 1-s, 2-level set of a clip drawn on the male body, no --limit: the root path is the
    looped clip's scaled by the leg ratio, the joint angles are the clip's, the retargeting is in
    the manifest, and the maximum is the kinematic rule's."""
    from simulation.bodies.humanoid import geometry
    from simulation.mocap.clips import load_clip
    from simulation.mocap.looping import loop_clip

    out = tmp_path / "sets"
    argv = ["precompute", "--mocap", str(CLIP), "--body", "male", "--levels", "2",
            "--duration", "1", "--size", "160x120", "--workers", "1", "--quiet", "--out",
            str(out)]
    assert _status(argv) == 0
    folder = next(out.iterdir())
    manifest = verify_set(folder)
    clip = load_clip(CLIP)
    looped = loop_clip(clip, 1.0, 30.0).motion
    geo = geometry("male")
    ratio = (geo.thigh_m + geo.shank_m) / clip.leg_length_m
    retarget = manifest.source.loop.seam["retarget"]
    assert retarget["body"] == "male" and retarget["leg_scale"] == pytest.approx(ratio)
    assert {"knee", "ankle", "elbow", "wrist"} <= set(retarget["position_error_cm"])
    assert all(np.isfinite(v) for v in retarget["position_error_cm"].values())
    level0, level1 = _trajectories(folder)
    np.testing.assert_allclose(level0.root_pos_m[:, :2], ratio * looped.root_pos_m[:, :2],
                               atol=1e-9)
    travel = np.ptp(looped.root_pos_m[:, 0])
    assert abs(ratio - 1) * travel > 1e-3, "the scaled path differs measurably from the clip's"
    # z: scaled, then one constant lift so the body stands on the floor
    lift = level0.root_pos_m[:, 2] - ratio * looped.root_pos_m[:, 2]
    np.testing.assert_allclose(lift, lift[0], atol=1e-9)
    np.testing.assert_allclose(level0.angles_rad, looped.angles_rad, atol=1e-12)
    # the noise goes on the joint angles after retargeting: every level has the same root path
    np.testing.assert_array_equal(level1.root_pos_m, level0.root_pos_m)
    assert np.abs(level1.angles_rad - level0.angles_rad).max() > 0.01
    assert manifest.maximum.how.startswith("rule kinematic")
    assert manifest.levels[1].amplitude_rad_p2p == pytest.approx(manifest.maximum.rad_p2p)


def test_a_killed_runs_leftovers_are_cleared_and_the_lock_is_exclusive(tmp_path):
    import threading

    request = validated_prepared(_request())
    from simulation.pipeline.render import load_render_settings

    inputs = set_inputs(request, _source().id_inputs, noise_spec(request),
                           maximum_inputs(request), load_render_settings().to_manifest())
    set_id = set_id_of(inputs)
    leftover = tmp_path / f".{set_id}-killed"
    leftover.mkdir()
    (leftover / "level-00.mp4").write_bytes(b"half")
    order: list[str] = []
    lock = tmp_path / f".{set_id}.lock"

    def second() -> None:
        with SetLock(lock):
            order.append("second")

    with SetLock(lock):
        waiter = threading.Thread(target=second)
        waiter.start()
        time.sleep(0.3)
        order.append("first")
    waiter.join(timeout=10)
    assert order == ["first", "second"]
    assert not lock.exists(), "the holder removes the lock file"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(build_module, "_build_new",
                      lambda *a, **k: sorted(p.name for p in tmp_path.iterdir()))
        seen = build_set(_request(), tmp_path, workers=1, source=_source())
    assert seen == [f".{set_id}.lock"], "the killed run's folder is gone before the build starts"


def test_simulated_runner_set_with_limit_auto(tmp_path, monkeypatch):
    """The simulated path end to end (sensor noise, the runner's own body) with `--limit auto`:
    the entry's limit, stepped down by set_maximum if the set's own seed falls. It runs once the
    runner's tuned parameters keep it up through the warm-up and 1.5 s of running."""
    from simulation.core.manifest import sha256_file
    from simulation.core.paths import params_path
    from simulation.runner.simulate import simulate

    trial = simulate("male", duration_s=1.5, rng=simulation_rng(1))
    if trial.fell:
        pytest.skip(f"the male runner falls unperturbed at t = {trial.fell_at_s:.2f} s "
                    f"({trial.fall_reason}): not tuned yet")
    limits = tmp_path / "limits.toml"
    limits.write_text(limits_toml(
        "male", "in_phase_sine", "sensor", limit_rad_p2p=0.25, limit_pct_p2p=20.0, horizon_s=1.5,
        seeds=[1, 2], criterion_fraction=0.5, curve_amplitude=[0.0, 0.25, 0.3],
        curve_survivors=[2, 1, 0], curve_fell_seeds=[[], [1], [1, 2]],
        params_sha256=sha256_file(params_path("male"))))
    monkeypatch.setattr(maximum_module, "LIMITS_TOML", limits)
    request = SetRequest(runner="male", noise="in_phase_sine", seed=1, levels=2,
                            duration_s=1.5, fps=30, width=160, height=120)
    seen: list[str] = []
    folder = build_set(request, tmp_path / "sets", workers=1,
                          progress=lambda s, d, t: seen.append(s))
    manifest = verify_set(folder)
    assert manifest.stability.limit_rad_p2p == 0.25 and manifest.stability.seeds == [1, 2]
    assert manifest.stability.curve_amplitudes_rad == [0.0, 0.25, 0.3]
    assert manifest.stability.curve_survivors == [2, 1, 0]
    assert manifest.stability.criterion_fraction == 0.5
    assert 0 < manifest.maximum.rad_p2p <= 0.25 and "stability limit" in manifest.maximum.how
    assert manifest.levels[1].amplitude_rad_p2p == manifest.maximum.rad_p2p
    assert not manifest.levels[1].fell
    assert "limit search" in seen and manifest.timings_s["limit search"] > 0
    assert manifest.source.kind == "simulation" and manifest.source.runner == "male"
    assert manifest.noise.injection == "sensor"
    motions = _trajectories(folder)
    assert all(m.n_frames == 45 for m in motions)
    # Level 0 is the unperturbed run: the same as simulating without noise.
    np.testing.assert_array_equal(motions[0].angles_rad, trial.video_motion(30.0).angles_rad[:45])
    assert manifest.levels[1].checks.rms_arm_deviation_rad > 0
    # Issue 20: the drawn feet rest on the floor (the male's firm foot contact) and no two
    # bodies pass through each other in the unperturbed run.
    level0 = manifest.levels[0].checks
    assert not level0.penetration and level0.foot_depth_p95_cm is not None
    assert level0.foot_depth_p95_cm <= 0.5


def test_stability_curve_validates_and_a_mismatch_is_named():
    from pydantic import ValidationError

    from simulation.core.manifest import StabilityInfo

    ok = StabilityInfo(seeds=[0, 1, 2], curve_amplitudes_rad=[0.0, 0.2, 0.4],
                       curve_survivors=[3, 2, 0], criterion_fraction=0.9)
    assert ok.curve_survivors == [3, 2, 0]
    assert StabilityInfo().curve_amplitudes_rad == [], "manifests without a curve still validate"
    for bad, field in (
        ({"curve_amplitudes_rad": [0.0, 0.2], "curve_survivors": [3]}, "curve_survivors"),
        ({"curve_amplitudes_rad": [0.0, 0.2], "curve_survivors": [3, 4]}, "curve_survivors"),
        ({"curve_amplitudes_rad": [0.2, 0.1], "curve_survivors": [3, 3]}, "curve_amplitudes_rad"),
        ({"curve_amplitudes_rad": [-0.1], "curve_survivors": [3]}, "curve_amplitudes_rad"),
        ({"criterion_fraction": 1.5}, "criterion_fraction"),
    ):
        with pytest.raises(ValidationError, match=field):
            StabilityInfo(seeds=[0, 1, 2], **bad)


@pytest.mark.parametrize("injection, gain", [("sensor", 1.0), ("torque", 120.0)])
def test_limit_auto_copies_the_curve_in_rad(injection, gain, tmp_path, monkeypatch):
    """`--limit auto` puts the limits entry's survival curve in the stability section, in rad
    (torque entries count N m: divided by the reference gain k)."""
    from simulation.limits.set_maximum import SetMaximum

    units = "rad" if injection == "sensor" else "N m"
    limits = tmp_path / "limits.toml"
    limit = {"limit_rad_p2p": 0.5} if injection == "sensor" else {
        "limit_nm_p2p": 0.5 * gain, "limit_rad_equivalent_p2p": 0.5}
    limits.write_text(limits_toml(
        "male", "in_phase_sine", injection, units=units, **limit, criterion_fraction=0.5,
        curve_amplitude=[0.0, 0.5 * gain, 0.6 * gain], curve_survivors=[2, 1, 0],
        curve_fell_seeds=[[], [1], [0, 1]], reference_gain_nm_per_rad=gain))
    monkeypatch.setattr(maximum_module, "LIMITS_TOML", limits)
    found = SetMaximum(value=0.5 * gain, units=units, limit=0.5 * gain, bound=None,
                       won="limit", steps_down=0, seed=0, fell_levels=(), gain_nm_per_rad=gain)
    monkeypatch.setattr(maximum_module, "set_maximum_for", lambda *a, **k: found)

    class Table:
        reference_p2p_rad = 1.0
        reference_dof = "shoulder_l_y"

    request = SetRequest(runner="male", noise="in_phase_sine", injection=injection,
                            limit="auto", seed=0, levels=2)
    maximum, stability, _, _ = find_maximum(request, Table(), None)
    assert maximum["rad_p2p"] == pytest.approx(0.5)
    assert stability["curve_amplitudes_rad"] == pytest.approx([0.0, 0.5, 0.6])
    assert stability["curve_survivors"] == [2, 1, 0]
    assert stability["criterion_fraction"] == 0.5


def test_a_catch_clip_is_built_beside_the_levels_only_when_asked(tmp_path):
    plain = build_set(_request(), tmp_path, workers=1, source=_source())
    caught = build_set(_request(catch=True), tmp_path, workers=1, source=_source())
    assert plain.name != caught.name, "the catch clip is an input of the set id"
    assert "catch" not in json.loads((plain / "manifest.json").read_text())
    manifest = verify_set(caught)  # every file, the catch clip's included, matches its hash
    clip = manifest.catch
    assert clip is not None and (caught / clip.video).is_file() and clip.video == "catch.mp4"
    assert clip.amplitude_rad_p2p == pytest.approx(2 * manifest.maximum.rad_p2p)
    assert "2 x the set's maximum" in clip.why  # a prepared source has no clip skeleton
    assert clip.checks.rms_arm_deviation_rad > manifest.levels[-1].checks.rms_arm_deviation_rad
    assert [lv.video for lv in manifest.levels] == [lv.video for lv in verify_set(plain).levels]
    (caught / "catch.mp4").write_bytes(b"tampered")
    with pytest.raises(ManifestError, match="catch.mp4"):
        verify_set(caught)
    with pytest.raises(PrecomputeError, match="catch: must be true or false"):
        _request(catch="yes", mocap=CLIP).validated()


def test_the_arm_deviation_compares_frames_at_the_same_gait_phase():
    """A run that drifts in gait phase (a slightly slower stride, same movement) deviates little
    from level 0 in gait-phase coordinates, though much frame by frame."""
    from simulation.pipeline.levels import level_checks

    base = syn.motion(duration_s=4.0)
    dofs = ("shoulder_l_y", "shoulder_r_y", "elbow_l_y", "elbow_r_y")
    slow_u = base.cycle_u * 0.93  # the same cycle, 7 % slower
    col = {d: i for i, d in enumerate(base.dof_names)}
    angles = base.angles_rad.copy()
    for side, sign in (("l", 1.0), ("r", -1.0)):
        angles[:, col[f"shoulder_{side}_y"]] = sign * 0.6 * np.sin(2 * np.pi * slow_u)
        angles[:, col[f"elbow_{side}_y"]] = 1.4 + 0.3 * np.sin(2 * np.pi * slow_u + 0.5)
    drifted = replace(base, angles_rad=angles, cycle_u=slow_u)
    noisy = replace(drifted, angles_rad=angles + 0.05 * np.sin(np.arange(len(angles)))[:, None])
    checks = level_checks([base, drifted, noisy], dofs)
    assert checks[0]["rms_arm_deviation_rad"] == 0.0
    assert checks[1]["rms_arm_deviation_rad"] < 0.01  # only interpolation error
    columns = [col[d] for d in dofs]
    clock = float(np.sqrt(np.mean((drifted.angles_rad - base.angles_rad)[:, columns] ** 2)))
    assert clock > 0.2, "frame by frame the drift would dominate"
    assert checks[2]["rms_arm_deviation_rad"] > checks[1]["rms_arm_deviation_rad"] + 0.02


def test_the_set_maximum_checks_the_sets_own_runs(tmp_path, monkeypatch):
    """`--limit auto` steps the maximum down on exactly the runs the set's levels will be: the
    set's duration, seed and noise setup (not the limits entry's 10-s horizon)."""
    from simulation.limits.set_maximum import SetMaximum

    seen: dict = {}
    found = SetMaximum(value=0.5, units="rad", limit=0.5, bound=None, won="stability_limit",
                       steps_down=0, seed=1, fell_levels=(), gain_nm_per_rad=1.0)

    def fake_set_maximum_for(*args, **kwargs):
        seen["survives"] = kwargs["level_survives"]
        return found

    def fake_simulate_runner(runner, request, seed, perturbation):
        seen["run"] = (runner, request.duration_s, seed, perturbation)

        class Run:
            fell = False
        return Run()

    monkeypatch.setattr(maximum_module, "set_maximum_for", fake_set_maximum_for)
    monkeypatch.setattr(maximum_module, "simulate_runner", fake_simulate_runner)
    monkeypatch.setattr(maximum_module, "read_limit", lambda *a, **k: _entry_for_auto())
    request = SetRequest(runner="male", noise="in_phase_sine", seed=1, levels=2, duration_s=3.0,
                         limit="auto").validated()
    setup, table = noise_setup(request, syn.motion(duration_s=3.0))
    src = Source(manifest={}, id_inputs={}, nominal=syn.motion(duration_s=3.0), body_xml="",
                 runner="male", sim_seed=1)
    find_maximum(request, table, None,
                 survives=maximum_module.set_run_survives(request, src, setup))
    assert seen["survives"](0.2) is True
    runner, duration_s, seed, perturbation = seen["run"]
    assert (runner, duration_s, seed) == ("male", 3.0, 1)
    assert perturbation.dofs == tuple(setup.spec.dofs)


def _entry_for_auto():
    from simulation.core.limits import LimitEntry
    from tests.support.limits import full_entry

    return LimitEntry.model_validate(full_entry(seeds=[1, 2]))


def test_the_manifest_records_the_in_phase_knot_phases(tmp_path):
    folder = build_set(_request(), tmp_path, workers=1, source=_source())
    manifest = verify_set(folder)
    knots = manifest.noise.parameters["knot_phases"]
    assert set(knots) == set(manifest.noise.dofs)
    assert all(0 <= k["max"] < 1 and 0 <= k["min"] < 1 for k in knots.values())
    white = build_set(_request(noise="white"), tmp_path, workers=1, source=_source())
    assert "knot_phases" not in verify_set(white).noise.parameters
