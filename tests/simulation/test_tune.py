"""CMA-ES tuning: reproducible from its seed, writes a complete params file."""

from __future__ import annotations

import tomllib

import mujoco
import numpy as np
import pytest

from simulation.controller import ControllerParams
from simulation.simulate import load_params
from simulation.tune import (
    SEARCH_SPACE,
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
