"""`stridelab table scaling|mocap` and `stridelab figures noise|runner`."""

from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest

from app.cli import main
from research import scaling_report
from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.core.paths import mocap_dir
from simulation.noise.scaling import dof_type, scale_table

CLIPS = mocap_dir()
CLIP = CLIPS / "09_01.bvh"


def _has(module: str, name: str | None = None) -> bool:
    if importlib.util.find_spec(module) is None:
        return False
    return name is None or hasattr(importlib.import_module(module), name)


HAS_LOOPING = CLIP.is_file() and (
    _has("simulation.mocap", "loop_clip") or _has("simulation.mocap.looping", "loop_clip")
)
needs_clips = pytest.mark.skipif(not HAS_LOOPING, reason="needs load_clip/loop_clip and ../shared")


def test_table_scaling_prints_the_papers_table_1(capsys):
    assert main(["table", "scaling", "--no-runners", "--no-clips"]) == 0
    out = capsys.readouterr().out
    lines = {line.split("  ")[0]: line.split() for line in out.splitlines()}
    assert lines["paper Table 1, male"][4:8] == ["0.23", "1.00", "0.07", "0.11"]
    assert lines["paper Table 1, female"][4:8] == ["0.21", "1.00", "0.09", "0.09"]
    assert "shoulder_x" in out and "elbow_y" in out


def test_table_scaling_json_and_runner_without_params(capsys, tmp_path):
    assert main(["table", "scaling", "--no-runners", "--no-clips", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["source"] for r in rows] == ["paper Table 1, male", "paper Table 1, female"]
    assert rows[0]["type_scale"]["shoulder_z"] == 0.07
    row = scaling_report.runner_row("female", duration_s=1.0, fps=30.0, seed=0, params_dir=tmp_path)
    assert row.type_scale == {} and "no params file" in row.note


def test_empty_clips_folder_is_a_note(capsys, tmp_path):
    assert main(["table", "scaling", "--no-runners", "--clips", str(tmp_path)]) == 0
    assert f"note: no .bvh clips in {tmp_path}" in capsys.readouterr().out


@needs_clips
def test_table_scaling_measures_a_real_clip(capsys, tmp_path):
    (tmp_path / CLIP.name).symlink_to(CLIP)
    assert main(["table", "scaling", "--no-runners", "--json", "--clips", str(tmp_path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    clip_row = rows[-1]
    assert clip_row["source"] == "clip 09_01" and clip_row["kind"] == "clip"

    load_clip, loop_clip = scaling_report.mocap_api()
    motion = loop_clip(load_clip(CLIP), 10.0, 30.0).motion
    # Independently of scale_table: per-cycle ranges straight from the looped motion.
    cycle = np.floor(motion.cycle_u)
    full = [c for c in np.unique(cycle) if c >= motion.cycle_u[0] and c + 1 <= motion.cycle_u[-1]]
    ranges = {}
    for dof in ARM_NOISE_DOFS:
        values = motion.dof(dof)
        ranges.setdefault(dof_type(dof), []).append(
            np.mean([np.ptp(values[cycle == c]) for c in full])
        )
    type_range = {t: float(np.mean(v)) for t, v in ranges.items()}
    largest = max(type_range.values())
    for t, value in type_range.items():
        assert math.isclose(clip_row["type_scale"][t], value / largest, rel_tol=1e-9)
    assert clip_row["type_scale"]["shoulder_y"] == 1.0  # the arm swing is the largest range
    assert clip_row["n_cycles"] == len(full) >= 5
    assert scale_table(motion).reference_p2p_rad == pytest.approx(clip_row["reference_p2p_rad"])


@pytest.mark.parametrize(
    ("argv", "parameter"),
    [
        (["table", "scaling", "--no-runners", "--clips", "/nonexistent/clips"], "--clips"),
        (["table", "scaling", "--no-clips", "--no-runners", "--fps", "0"], "--fps"),
        (["table", "scaling", "--no-clips", "--no-runners", "--duration-s", "nan"], "--duration-s"),
        (["table", "scaling", "--no-clips", "--no-runners", "--seed", "-2"], "--seed"),
        (["figures", "noise", "--seed", "-1"], "--seed"),
        (["figures", "noise", "--amplitude-pct", "nan"], "--amplitude-pct"),
        (["figures", "noise", "--clip", "/nonexistent/clip.bvh"], "--clip"),
    ],
)
def test_bad_arguments_exit_2_naming_the_parameter(argv, parameter, capsys, tmp_path):
    assert main([*argv, *(["--out", str(tmp_path)] if argv[0] == "figures" else [])]) == 2
    assert parameter in capsys.readouterr().err


def test_unknown_table_or_runner_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["table", "nonsense"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["figures", "runner", "--runner", "child"])
    assert exc.value.code == 2


@needs_clips
def test_figures_noise_writes_both_pngs(capsys, tmp_path):
    import matplotlib.image

    out = tmp_path / "figs"
    assert main(["figures", "noise", "--out", str(out), "--clip", str(CLIP)]) == 0
    printed = capsys.readouterr().out.split()
    for name in ("noise-fig1.png", "noise-fig2.png"):
        path = out / name
        assert str(path) in printed
        image = matplotlib.image.imread(path)
        assert image.shape[0] >= 300 and image.shape[1] >= 900
        # Not blank: drawn lines make dark pixels.
        assert (image[..., :3].mean(axis=2) < 0.3).mean() > 0.002


@pytest.mark.skipif(
    not (CLIP.is_file() and _has("research.mocap_report", "main")), reason="needs the report"
)
def test_table_mocap_passes_its_options_to_the_mocap_report(capsys, tmp_path):
    for name in ("09_01.bvh", "09_02.bvh"):  # two: the report's spreads need more than one
        (tmp_path / name).symlink_to(CLIPS / name)
    assert main(["table", "mocap", "--clips", str(tmp_path), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) >= 1 and "09_02" in json.dumps(rows)


class _Run:
    """Stands in for a simulate() Trajectory: the report only reads these three members."""

    def __init__(self, motion, fell_at_s=None):
        self._motion = motion
        self.fell = fell_at_s is not None
        self.fell_at_s = fell_at_s

    def video_motion(self, fps):
        assert fps == 30.0
        return self._motion

    @property
    def physics_motion(self):
        return self._motion


def test_runner_row_scales_the_unperturbed_run_or_reports_a_fall(monkeypatch, tmp_path):

    from tests.simulation.test_scaling import synthetic_motion

    (tmp_path / "male.toml").write_text("")
    p2p = dict.fromkeys(ARM_NOISE_DOFS, 0.3)
    p2p["shoulder_l_y"] = p2p["shoulder_r_y"] = 1.2
    calls = []

    def fake_simulate(runner, *, duration_s, rng, **kwargs):
        calls.append((runner, duration_s, kwargs))
        return _Run(synthetic_motion(p2p))

    monkeypatch.setattr(scaling_report, "simulate", fake_simulate)
    row = scaling_report.runner_row("male", duration_s=10.0, fps=30.0, seed=3, params_dir=tmp_path)
    assert calls == [("male", 10.0, {})]  # unperturbed: no perturbation argument
    assert row.type_scale["shoulder_y"] == 1.0
    assert row.type_scale["elbow_y"] == pytest.approx(0.25)
    assert row.reference_p2p_rad == pytest.approx(1.2)

    monkeypatch.setattr(
        scaling_report, "simulate", lambda *a, **k: _Run(synthetic_motion(p2p), -4.2)
    )
    row = scaling_report.runner_row("male", duration_s=10.0, fps=30.0, seed=3, params_dir=tmp_path)
    assert row.type_scale == {} and "fell at t = -4.20 s (in the warm-up)" in row.note


def test_figures_noise_from_a_runner_or_its_fall(monkeypatch, capsys, tmp_path):
    import matplotlib.image

    from research import noise_figures
    from tests.simulation.test_scaling import synthetic_motion

    p2p = dict.fromkeys(ARM_NOISE_DOFS, 0.3)
    p2p["shoulder_l_y"] = p2p["shoulder_r_y"] = 1.5
    monkeypatch.setattr(
        noise_figures, "simulate", lambda *a, **k: _Run(synthetic_motion(p2p))
    )
    assert main(["figures", "noise", "--runner", "male", "--out", str(tmp_path)]) == 0
    assert matplotlib.image.imread(tmp_path / "noise-fig2.png").shape[1] >= 900
    monkeypatch.setattr(
        noise_figures, "simulate", lambda *a, **k: _Run(synthetic_motion(p2p), 1.5)
    )
    assert main(["figures", "noise", "--runner", "female", "--out", str(tmp_path)]) == 2
    assert "--runner: the unperturbed run of runner female fell" in capsys.readouterr().err
