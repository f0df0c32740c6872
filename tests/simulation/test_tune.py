"""CMA-ES tuning: reproducible from its seed, writes a complete params file."""

from __future__ import annotations

import tomllib

import mujoco
import numpy as np
import pytest

from research.tune import (
    SEARCH_SPACE,
    TUNING_SEED_FLOOR,
    Episode,
    SmoothArmNoise,
    TuneConfig,
    TuneError,
    _episodes,
    decode,
    encode,
    params_document,
    tune,
    write_params,
)
from simulation.runner.controller import ControllerParams
from simulation.runner.simulate import load_params


def _cfg(**kw):
    return TuneConfig(runner="male", seed=5, generations=2, population=4, episode_s=2.0,
                      episodes_clean=1, episodes_noisy=1, processes=1, **kw)  # fmt: skip


def test_two_generations_twice_give_the_same_result(tmp_path):
    base = load_params("male").controller
    a = tune(_cfg(), base)
    b = tune(_cfg(), base)
    assert len(a.history) == 2 and a.evaluations == 8
    np.testing.assert_array_equal(a.mean_x, b.mean_x)
    assert a.params == b.params
    assert [h["median"] for h in a.history] == [h["median"] for h in b.history]
    # The mean moved: the optimiser did something.
    assert not np.array_equal(a.mean_x, encode(base))
    path = tmp_path / "male.toml"
    write_params(path, params_document(_cfg(), a))
    doc = tomllib.loads(path.read_text())
    assert doc["meta"]["mujoco_version"] == mujoco.__version__
    assert doc["meta"]["tuning_seed"] == 5 and doc["meta"]["tuning_wall_s"] >= 0
    assert doc["meta"]["commit"] and doc["objective_weights"]["survival"] > 0
    assert load_params("male", path).controller == a.params


def test_encode_decode_roundtrip_inside_the_box():
    p = ControllerParams()
    back = decode(encode(p), p)
    for name, (lo, hi) in SEARCH_SPACE.items():
        original = min(max(getattr(p, name), lo), hi)
        assert getattr(back, name) == pytest.approx(original)


def test_tuning_seeds_never_meet_held_out_odd_seeds():
    eps = [e for g in range(20) for e in _episodes(_cfg(), g)]
    assert all(e.seed % 2 == 0 for e in eps)
    assert len({e.seed for e in eps}) == len(eps)


def test_tuning_seeds_never_meet_the_stability_seeds():
    from simulation.limits.trials import DEFAULT_SEEDS

    eps = [e for g in range(20) for e in _episodes(_cfg(), g)]
    assert min(e.seed for e in eps) >= 2 * TUNING_SEED_FLOOR > 100 * max(DEFAULT_SEEDS)


def test_tuning_noise_is_zero_in_warmup_and_bounded():
    noise = SmoothArmNoise(0.65, np.random.default_rng(0))
    assert not noise(-0.1, 0.0).any()
    values = np.array([noise(t, 0.0) for t in np.linspace(0, 3, 200)])
    assert values.max() <= 0.325 + 1e-12 and values.min() >= -0.325 - 1e-12


def test_bad_settings_name_the_setting():
    with pytest.raises(TuneError, match="population"):
        TuneConfig(runner="male", population=1)
    with pytest.raises(ValueError, match="runner"):
        TuneConfig(runner="robot")


def test_cli_rejects_bad_settings(capsys):
    from app.cli import main

    assert main(["tune", "--runner", "male", "--population", "1"]) == 2
    assert "population" in capsys.readouterr().err


def test_episode_counts_are_checked():
    with pytest.raises(TuneError, match="episodes_noisy"):
        TuneConfig(runner="male", episodes_noisy=-1)
    with pytest.raises(TuneError, match="at least one episode"):
        TuneConfig(runner="male", episodes_clean=0, episodes_noisy=0, episodes_slow=0)
    eps = _episodes(TuneConfig(runner="male", episodes_clean=3, episodes_noisy=0,
                               episodes_slow=2), 0)  # fmt: skip
    assert sum(e.speed_m_s is None and e.noise_p2p_rad == 0 for e in eps) == 3
    assert sum(e.speed_m_s == 3.0 for e in eps) == 2
    assert all(e.duration_s is None for e in eps)  # every episode lasts episode_s
    with pytest.raises(TuneError, match="slow_episode_s"):
        TuneConfig(runner="male", slow_episode_s=0.0)


def test_slow_episodes_can_run_longer_than_the_others(tmp_path):
    from app.cli import main
    from research.tune import evaluate_candidate

    cfg = TuneConfig(runner="male", episodes_clean=1, episodes_noisy=1, episodes_slow=2,
                     slow_episode_s=40.0)  # fmt: skip
    eps = _episodes(cfg, 0)
    assert [e.duration_s for e in eps if e.speed_m_s == 3.0] == [40.0, 40.0]
    assert [e.duration_s for e in eps if e.speed_m_s is None] == [None, None]
    # The episode's own duration is the one simulated: a fall after 1.5 s costs survival only
    # in an episode long enough to reach it.
    base = load_params("male").controller
    fall = ControllerParams.from_dict({**base.to_dict(), "torso_kp_pitch": 0.0})
    weights = {"survival": 1.0}
    limits = (0.19, 3.0, (2.7, 3.3))
    short = evaluate_candidate(
        ("male", fall, [Episode(4, 0.0, duration_s=0.5)], 9.0, weights, limits, None, 0.05))
    long = evaluate_candidate(("male", fall, [Episode(4, 0.0)], 9.0, weights, limits, None, 0.05))
    assert short == 0.0 and long > 0.5
    out, log = tmp_path / "p.toml", tmp_path / "t.log"
    rc = main(["tune", "--runner", "male", "--generations", "1", "--population", "2",
               "--episode-s", "0.5", "--processes", "1", "--episodes-clean", "0",
               "--episodes-noisy", "0", "--slow-episode-s", "0.7",
               "--out", str(out), "--log", str(log)])  # fmt: skip
    assert rc == 0
    assert tomllib.loads(out.read_text())["meta"]["slow_episode_s"] == 0.7
    assert main(["tune", "--runner", "male", "--slow-episode-s", "-1"]) == 2


def test_heading_and_knee_terms_measure_the_run():
    from research.tune import (
        DEFAULT_WEIGHTS,
        HEADING_MAX_DEG,
        KNEE_P2P_MIN_RAD,
        Episode,
        _joint_p2p,
        episode_cost,
    )
    from simulation.runner.gait import windowed_drift
    from simulation.runner.simulate import simulate

    male = load_params("male")
    base, contact = male.controller, male.contact  # the gait and the body it was tuned on
    _, short = episode_cost("male", base, Episode(4, 0.0), 4.0, DEFAULT_WEIGHTS, contact=contact)
    assert short["heading"] == 0.0  # no full 10-s window to measure
    cost, terms = episode_cost("male", base, Episode(4, 0.0), 11.0, DEFAULT_WEIGHTS,
                               contact=contact)  # fmt: skip
    assert cost == pytest.approx(sum(DEFAULT_WEIGHTS[k] * v for k, v in terms.items()))
    ss = np.random.SeedSequence(4)
    tr = simulate("male", duration_s=11.0, warmup_s=0.0,
                  rng=np.random.default_rng(ss.spawn(2)[0]), params=male)  # fmt: skip
    assert not tr.fell
    heading_deg = np.degrees(windowed_drift(tr, 10.0, 0.0)[0])
    assert terms["heading"] == pytest.approx(max(0.0, heading_deg - HEADING_MAX_DEG))
    knee = _joint_p2p(tr, "knee")
    # The committed male's knee swings well over a radian per stride.
    assert 1.0 < knee < 3.0
    assert terms["knee_range"] == pytest.approx(max(0.0, KNEE_P2P_MIN_RAD - knee) / 0.1)


def test_cli_saves_a_resumable_mean_and_the_params(tmp_path):
    from app.cli import main

    out, log = tmp_path / "male.toml", tmp_path / "t.log"
    rc = main(["tune", "--runner", "male", "--seed", "3", "--generations", "1",
               "--population", "2", "--episode-s", "1", "--processes", "1",
               "--episodes-clean", "1", "--episodes-noisy", "0", "--episodes-slow", "0",
               "--out", str(out), "--log", str(log)])  # fmt: skip
    assert rc == 0
    doc = tomllib.loads(out.read_text())
    assert doc["meta"]["episodes_noisy"] == 0 and doc["meta"]["episodes_slow"] == 0
    mean = load_params("male", log.with_suffix(".mean.toml"))
    assert mean.controller == load_params("male", out).controller
    assert main(["tune", "--runner", "male", "--episodes-clean", "-1"]) == 2
    # Options left out take TuneConfig's defaults.
    assert main(["tune", "--runner", "male", "--generations", "1", "--population", "2",
                 "--episode-s", "0.5", "--processes", "1", "--out", str(out),
                 "--log", str(log)]) == 0  # fmt: skip
    meta = tomllib.loads(out.read_text())["meta"]
    defaults = TuneConfig(runner="male")
    assert (meta["episodes_clean"], meta["episodes_noisy"], meta["episodes_slow"]) == (
        defaults.episodes_clean, defaults.episodes_noisy, defaults.episodes_slow)
    assert meta["stance_min_s"] == defaults.stance_min_s


def test_speed_within_the_tolerance_is_free_and_beyond_it_linear():
    from research.tune import SPEED_TOLERANCE, speed_term

    assert speed_term(3.5 * (1 + 0.9 * SPEED_TOLERANCE), 3.5, 1.0) == 0.0
    assert speed_term(3.5 * (1 - 0.9 * SPEED_TOLERANCE), 3.5, 1.0) == 0.0
    assert speed_term(3.5 * 0.8, 3.5, 1.0) == pytest.approx(0.2 - SPEED_TOLERANCE)
    assert speed_term(3.5 * 0.8, 3.5, 0.5) == pytest.approx(0.5 * (0.2 - SPEED_TOLERANCE))
    # A narrower band prices a speed the default band lets pass.
    assert speed_term(3.5 * 0.96, 3.5, 1.0, tolerance=0.02) == pytest.approx(0.02)
    assert speed_term(3.5 * 0.99, 3.5, 1.0, tolerance=0.02) == 0.0


def test_speed_tolerance_is_checked_and_recorded(tmp_path):
    from app.cli import main

    with pytest.raises(TuneError, match="speed_tolerance"):
        TuneConfig(runner="male", speed_tolerance=-0.01)
    out, log = tmp_path / "p.toml", tmp_path / "t.log"
    rc = main(["tune", "--runner", "male", "--generations", "1", "--population", "2",
               "--episode-s", "0.3", "--processes", "1", "--episodes-noisy", "0",
               "--episodes-slow", "0", "--speed-tolerance", "0.02", "--out", str(out),
               "--log", str(log)])  # fmt: skip
    assert rc == 0
    assert tomllib.loads(out.read_text())["meta"]["speed_tolerance"] == 0.02
    assert main(["tune", "--runner", "male", "--speed-tolerance", "0.9", "--out", str(out),
                 "--log", str(log)]) != 0


def test_stance_threshold_is_a_setting_the_cost_uses():
    from research.tune import DEFAULT_WEIGHTS, Episode, episode_cost

    with pytest.raises(TuneError, match="stance_min_s"):
        TuneConfig(runner="male", stance_min_s=0.0)
    base = load_params("male").controller
    _, low = episode_cost("male", base, Episode(8, 0.0), 3.0, DEFAULT_WEIGHTS, stance_min_s=0.05)
    _, high = episode_cost("male", base, Episode(8, 0.0), 3.0, DEFAULT_WEIGHTS, stance_min_s=0.4)
    assert low["stance"] == 0.0  # every stance is longer than 50 ms
    assert high["stance"] > 10.0  # and shorter than 0.3 s, 100 ms under 0.4 s


def test_force_threshold_and_cadence_band_are_settings_the_cost_uses(tmp_path):
    from app.cli import main
    from research.tune import DEFAULT_WEIGHTS, Episode, episode_cost

    with pytest.raises(TuneError, match="force_max_bw"):
        TuneConfig(runner="male", force_max_bw=0.5)
    with pytest.raises(TuneError, match="cadence_hz"):
        TuneConfig(runner="male", cadence_hz=(3.3, 2.7))
    base = load_params("male").controller
    ep = Episode(8, 0.0)
    _, default = episode_cost("male", base, ep, 3.0, DEFAULT_WEIGHTS, force_max_bw=3.5)
    _, low = episode_cost("male", base, ep, 3.0, DEFAULT_WEIGHTS, force_max_bw=1.5)
    assert default["force"] == 0.0  # the male's stance peaks are under 3.5 body weights
    assert low["force"] > 0.5  # and over 2
    _, narrow = episode_cost("male", base, ep, 3.0, DEFAULT_WEIGHTS, cadence_hz=(3.9, 4.0))
    assert narrow["cadence"] > 0.5 and default["cadence"] < narrow["cadence"]
    out, log = tmp_path / "p.toml", tmp_path / "t.log"
    rc = main(["tune", "--runner", "male", "--generations", "1", "--population", "2",
               "--episode-s", "0.5", "--processes", "1", "--force-max-bw", "2.5",
               "--cadence-hz", "2.45", "3.35", "--out", str(out), "--log", str(log)])  # fmt: skip
    assert rc == 0
    meta = tomllib.loads(out.read_text())["meta"]
    assert meta["force_max_bw"] == 2.5 and meta["cadence_hz"] == [2.45, 3.35]
    assert main(["tune", "--runner", "male", "--cadence-hz", "3", "2"]) == 2


def test_search_adds_a_dimension_and_is_recorded(tmp_path):
    from app.cli import main
    from research.tune import SEARCH_SPACE, decode, encode

    cfg = TuneConfig(runner="male", search={"thrust_ankle_torque_frac": (0.75, 1.0)})
    space = cfg.search_space
    assert len(space) == len(SEARCH_SPACE) + 1 and "thrust_ankle_torque_frac" in space
    base = load_params("male").controller
    x = encode(base, space)
    x[-1] = 0.0
    assert decode(x, base, space).thrust_ankle_torque_frac == 0.75
    with pytest.raises(TuneError, match="not a tunable"):
        TuneConfig(runner="male", search={"speed_m_s": (3.0, 4.0)})
    with pytest.raises(TuneError, match="low < high"):
        TuneConfig(runner="male", search={"lean_rad": (0.2, 0.1)})
    out, log = tmp_path / "p.toml", tmp_path / "t.log"
    rc = main(["tune", "--runner", "male", "--generations", "1", "--population", "2",
               "--episode-s", "0.5", "--processes", "1",
               "--search", "thrust_ankle_torque_frac=0.75:1.0",
               "--out", str(out), "--log", str(log)])  # fmt: skip
    assert rc == 0
    doc = tomllib.loads(out.read_text())
    assert doc["meta"]["search_added"] == {"thrust_ankle_torque_frac": [0.75, 1.0]}
    assert 0.75 <= doc["controller"]["thrust_ankle_torque_frac"] <= 1.0
    assert main(["tune", "--runner", "male", "--search", "lean_rad=0.1"]) == 2
    assert main(["tune", "--runner", "male", "--search", "no_such=0:1"]) == 2


def test_noisy_episodes_take_their_own_length_and_amplitudes(tmp_path):
    from app.cli import main

    cfg = TuneConfig(runner="male", episodes_clean=1, episodes_noisy=4, episodes_slow=1,
                     noisy_episode_s=60.0, noise_p2p_rad=(0.18, 0.65))  # fmt: skip
    eps = _episodes(cfg, 0)
    noisy = [e for e in eps if e.noise_p2p_rad > 0]
    assert [e.duration_s for e in noisy] == [60.0] * 4
    # Smooth and white noise alternate; the smooth ones take the amplitudes in turn.
    assert [(e.noise_kind, e.noise_p2p_rad) for e in noisy] == [
        ("smooth", 0.18), ("white", 0.2), ("smooth", 0.65), ("white", 0.2)]
    assert [e.duration_s for e in eps if e.noise_p2p_rad == 0] == [None, None]
    for bad in ({"noisy_episode_s": -1.0}, {"noise_p2p_rad": ()}, {"noise_p2p_rad": (0.0,)}):
        with pytest.raises(TuneError, match="noisy_episode_s|noise_p2p_rad"):
            TuneConfig(runner="male", **bad)
    out, log = tmp_path / "p.toml", tmp_path / "t.log"
    rc = main(["tune", "--runner", "male", "--generations", "1", "--population", "2",
               "--episode-s", "0.5", "--processes", "1", "--episodes-clean", "0",
               "--episodes-slow", "0", "--episodes-noisy", "1", "--noisy-episode-s", "0.6",
               "--noise-p2p-rad", "0.18", "--out", str(out), "--log", str(log)])  # fmt: skip
    assert rc == 0
    meta = tomllib.loads(out.read_text())["meta"]
    assert meta["noisy_episode_s"] == 0.6 and meta["noise_p2p_rad"] == [0.18]
    assert main(["tune", "--runner", "male", "--noise-p2p-rad", "0"]) == 2
