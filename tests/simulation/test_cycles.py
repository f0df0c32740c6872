"""Gait cycles by the kinematic touchdown rule (`simulation.mocap.cycles`), the clips' mean
cycle file the controller reads (`simulation.runner.reference`), and the likeness figures
(`research.likeness`) measured against it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulation.core.paths import mocap_dir
from simulation.mocap.contacts import cycle_u_from_contacts
from simulation.mocap.cycles import (
    CycleError,
    best_lag,
    cycle_curves,
    cycle_windows,
    knee_at_toe_off_rad,
    thigh_retraction_rad,
    zero_lag_correlation,
)
from simulation.runner.reference import REFERENCE_JOINTS, load_reference

RATE = 100.0


def _gait(n_cycles: float = 4.3, period: int = 70, stance: int = 22, shift: int = 5):
    """Synthetic foot points: each foot down for `stance` frames per `period`, the left half a
    period after the right; the right's first touchdown at frame `shift`."""
    n = int(n_cycles * period)
    frames = np.arange(n)
    points = {}
    for side, offset in (("r", shift), ("l", shift + period // 2)):
        down = ((frames - offset) % period) < stance
        z = np.where(down, 0.0, 0.1)
        x = np.where(down, 0.0, frames * 0.05)  # slow on the ground, fast in the air
        for joint in ("ankle", "toe"):
            points[f"{joint}_{side}"] = np.stack([x, np.zeros(n), z], axis=1)
    return points, n, period


def test_cycle_coordinate_is_zero_at_right_touchdowns_and_linear_between():
    from simulation.mocap.contacts import foot_contacts, touchdowns

    points, n, period = _gait()
    contacts = foot_contacts(points, RATE)
    u = cycle_u_from_contacts(contacts)
    tds = touchdowns(contacts["r"])
    assert len(tds) >= 3 and np.all(np.diff(tds) == period)
    for td in tds:
        assert u[td] % 1.0 == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(np.diff(u), 1.0 / period)


def test_cycle_windows_index_phase_from_right_touchdown():
    u = np.arange(0, 300) / 100.0 + 0.37  # starts mid-cycle
    angle = np.sin(2 * math.pi * u)
    win = cycle_windows(angle, u, n=50)
    assert win.shape == (2, 50, 1)
    np.testing.assert_allclose(win[0, :, 0], np.sin(2 * math.pi * np.arange(50) / 50), atol=1e-3)
    curves = cycle_curves(angle[:, None], u, ("a",), n=50)
    assert curves.range_rad[0] == pytest.approx(2.0, abs=0.01)
    with pytest.raises(CycleError, match="whole cycle"):
        cycle_windows(angle[:50], u[:50])


def test_correlation_and_lag_of_shifted_cycles():
    x = np.sin(2 * math.pi * np.arange(100) / 100)
    assert zero_lag_correlation(x, 3 * x + 1) == pytest.approx(1.0)
    lag, corr = best_lag(np.roll(x, 17), x)  # a copy 0.17 cycle late
    assert lag == pytest.approx(-0.17) and corr == pytest.approx(1.0)
    assert zero_lag_correlation(np.roll(x, 25), x) == pytest.approx(0.0, abs=1e-9)


def test_knee_at_toe_off_and_thigh_retraction_on_a_synthetic_gait():
    points, n, period = _gait()
    frames = np.arange(n)
    knee = {s: np.full(n, 0.8) for s in ("l", "r")}
    hip = {}
    for side, offset in (("r", 5), ("l", 5 + period // 2)):
        ph = ((frames - offset) % period) / period
        knee[side] = np.where(np.abs(ph - 0.33) < 0.02, 0.05, 0.8)  # extended just after toe-off
        # flexes to 0.6 at phase 0.8, back to 0.3 at touchdown
        hip[side] = np.interp(ph, [0.0, 0.35, 0.8, 1.0], [0.3, -0.4, 0.6, 0.3])
    toe_off = knee_at_toe_off_rad(points, RATE, knee)
    assert toe_off.size >= 4 and np.allclose(toe_off, 0.05)
    retraction = thigh_retraction_rad(points, RATE, hip)
    assert retraction.size >= 4 and np.allclose(retraction, 0.3, atol=0.05)


def test_reference_file_has_every_joint_and_interpolates_periodically():
    ref = load_reference()
    assert set(REFERENCE_JOINTS) <= set(ref.curves_rad) and ref.points == 100
    curve = ref.curves_rad["knee_r_y"]
    assert ref.value("knee_r_y", 0.0) == curve[0] and ref.value("knee_r_y", 1.0) == curve[0]
    assert ref.value("knee_r_y", 0.995) == pytest.approx(0.5 * (curve[-1] + curve[0]))
    assert ref.touchdown_phase["r"] == 0.0 and 0.4 < ref.touchdown_phase["l"] < 0.6
    # People's knee: flexed far more in swing than in stance.
    assert max(curve) > math.radians(90) and min(curve) < math.radians(20)


@pytest.mark.skipif(not mocap_dir().is_dir(), reason="the CMU clips are not beside the checkout")
def test_reference_file_is_what_the_clips_give():
    from research.clip_reference import main

    assert main(["--check"]) == 0


@pytest.mark.skipif(not mocap_dir().is_dir(), reason="the CMU clips are not beside the checkout")
def test_each_clip_correlates_with_the_clips_mean_cycle():
    from research.clip_reference import clip_cycles
    from simulation.mocap.clips import load_clips

    cycles = clip_cycles(load_clips(mocap_dir()))
    band = cycles.band_mean_rad
    k = REFERENCE_JOINTS.index("knee_r_y")
    corr = [zero_lag_correlation(c[:, k], band[:, k]) for c in cycles.mean_rad]
    assert min(corr) > 0.9


def test_likeness_figures_of_a_short_runner_simulation():
    from research.likeness import CURVES, likeness_cost, trajectory_likeness
    from simulation.runner.simulate import simulate

    tr = simulate("female", duration_s=3.0, rng=np.random.default_rng(1))
    fig = trajectory_likeness(tr)
    assert fig.cycles >= 3 and set(fig.correlation) == set(CURVES)
    assert all(-1.0 <= v <= 1.0 for v in fig.correlation.values())
    assert all(v > 0 for v in fig.range_ratio.values())
    assert likeness_cost(fig) >= 0.0 and isinstance(fig.failures(), list)
