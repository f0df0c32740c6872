"""The simulated pilot: observers through the HTTP flow on a local server of its own (a fresh
database), whose export equals the answers they gave; direct runs that reproduce the HTTP run's
answers from the same assignment code; the power summary of a short run (the 100-run check is
`make validate`); the observer model; and the command's errors."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from app.cli import main
from app.experiments.study_file import parse_study
from app.pilot.direct import simulate_run
from app.pilot.observers import ObserverError, draw_observer, parse_observer
from app.pilot.power import paired_power
from app.pilot.service import PilotConfig, PilotError, http_run, run_pilot
from tests.support.sets import build_set


def _study(ids: list[str], **changes: object) -> str:
    doc = {
        "slug": "pilot-two",
        "texts": {"consent": "You will watch videos."},
        "sets": [{"name": "sine", "set": ids[0]}, {"name": "white", "set": ids[1]}],
        "blocks": [{"name": "main", "trials": ["sine", "white"], "order": "latin_square",
                    "display_order": "shuffled"}],
        "catch": [{"kind": "instructed", "every": 2}],
        "exclusions": {"max_failed_catch": 0},
    }
    doc.update(changes)
    return tomli_w.dumps(doc)


@pytest.fixture
def two_sets(settings) -> dict[str, Path]:  # noqa: ANN001
    return {name: build_set(settings.media_dir, n_levels=10, n_frames=4, tag=name)
            for name in ("sine", "white")}


SPEC = "mean=3,between_sd=1.5,within_sd=2,effect=set:white=1,catch_fail=0.3"


def test_the_http_run_exports_exactly_the_answers_and_direct_runs_replay_it(
        two_sets, settings, tmp_path) -> None:  # noqa: ANN001
    study = parse_study(_study([f.name for f in two_sets.values()]))
    config = PilotConfig(20, parse_observer(SPEC), runs=1, seed=3)
    plan, infos, rows, check = http_run(study, two_sets, settings.media_dir, config, tmp_path,
                                        lambda _m: None)
    assert check["matches"] and check["rows"] == check["answers"] == 20 * 3
    # Run 0 by direct calls: the same rows, trial for trial (the same orders, observers and
    # draws); only shown positions differ, as they are drawn from each participant's token.
    direct = simulate_run(plan, infos, config.observer, 20, seed=3, run=0)
    keys = ("participant", "trial_index", "kind", "set", "block", "catch_passed", "excluded")
    assert [tuple(r[k] for k in keys) for r in rows] == [tuple(r[k] for k in keys)
                                                          for r in direct]
    main_levels = [(r["participant"], r["chosen_level"]) for r in rows if r["kind"] == "main"]
    assert main_levels == [(r["participant"], r["chosen_level"]) for r in direct
                           if r["kind"] == "main"]
    # catch_fail 0.3 over 20 instructed catch trials: some fail and are excluded.
    assert any(r["excluded"] for r in rows) and not all(r["excluded"] for r in rows)


def test_a_short_pilot_reports_estimates_and_power(two_sets, settings) -> None:  # noqa: ANN001
    study = parse_study(_study([f.name for f in two_sets.values()]))
    spec = parse_observer("mean=3,between_sd=1.5,within_sd=2,effect=set:white=1")
    rep = run_pilot(study, two_sets, settings.media_dir, PilotConfig(48, spec, runs=5, seed=1))
    assert rep["export_check"]["matches"]
    (effect,) = rep["effects"]
    assert effect["term"] == "set[white]" and effect["true"] == 1.0 and effect["runs"] == 5
    assert 0 <= effect["significant"] <= 5 and effect["kind"] == "power"
    assert 0.3 < effect["mean_estimate"] < 1.7
    pp = rep["paired_power"]
    expected = paired_power(mean=3, effect_a=0, effect_b=1, between_sd=1.5, within_sd=2,
                            n_levels=10, n=48)
    assert pp["analytic"] == pytest.approx(expected.power)
    assert pp["simulated_paired_t_hits"] <= 5 and pp["binomial_95_interval"][1] <= 5


def test_observer_model_and_its_spec() -> None:
    spec = parse_observer("mean=3,between_sd=0,within_sd=0,effect=set:white=1.4,"
                          "effect=block:second=-5")
    observer = draw_observer(spec, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    assert observer.level("white", "first", 10, rng) == 4  # round(3 + 1.4)
    assert observer.level("white", "second", 10, rng) == 0  # clipped
    assert observer.level("sine", "first", 3, rng) == 2  # clipped to N - 1
    noisy = draw_observer(parse_observer("mean=4.5,between_sd=1,within_sd=2"),
                          np.random.default_rng(2))
    draws = [noisy.level("x", "b", 10, np.random.default_rng(s)) for s in range(2000)]
    assert np.mean(draws) == pytest.approx(4.5 + noisy.intercept, abs=0.15)
    for bad, why in [("mean=x", "expected a number"), ("within_sd=-1", ">= 0"),
                     ("effect=set=1", "FACTOR:LEVEL=AMOUNT"), ("effect=person:a=1", "factor"),
                     ("catch_fail=2", "share"), ("speed=1", "unknown key"), ("mean", "key=value"),
                     ("mean=1,mean=2", "twice")]:
        with pytest.raises(ObserverError, match=why):
            parse_observer(bad)


def test_the_analytic_power_matches_a_brute_force_simulation() -> None:
    # E and SD of the rounded, clipped paired difference against 200,000 simulated pairs.
    rng = np.random.default_rng(0)
    u = rng.normal(0, 1.5, 200_000)
    a = np.clip(np.round(3 + u + rng.normal(0, 2, u.size)), 0, 9)
    b = np.clip(np.round(4 + u + rng.normal(0, 2, u.size)), 0, 9)
    res = paired_power(mean=3, effect_a=0, effect_b=1, between_sd=1.5, within_sd=2,
                       n_levels=10, n=48)
    assert res.mean_difference == pytest.approx((b - a).mean(), abs=0.01)
    assert res.sd_difference == pytest.approx((b - a).std(), abs=0.01)


def test_pilot_config_and_command_errors(two_sets, settings, monkeypatch, capsys) -> None:  # noqa: ANN001
    with pytest.raises(PilotError, match="participants"):
        PilotConfig(1, parse_observer("mean=3")).validated()
    monkeypatch.setenv("STRIDELAB_MEDIA_DIR", str(settings.media_dir))
    monkeypatch.setenv("STRIDELAB_VAR_DIR", str(settings.var_dir))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "study.toml"
        path.write_text(_study([f.name for f in two_sets.values()]))
        for args, why in [
            (["--participants", "4", "--observer", "mean=x"], "--observer: mean"),
            (["--participants", "4", "--observer", "effect=set:pink=1"], "pink"),
            (["--participants", "1"], "--participants: from 2"),
            (["--participants", "4", "--runs", "0"], "--runs: from 1"),
            (["--participants", "4", "--size", "63x48"], "--size"),
        ]:
            assert main(["study", "simulate", str(path), *args]) == 2
            assert why in capsys.readouterr().err
        missing = Path(tmp) / "missing.toml"
        missing.write_text(_study(["f" * 16, "e" * 16]))
        assert main(["study", "simulate", str(missing), "--participants", "4"]) == 2
        assert "no built set" in capsys.readouterr().err
        assert main(["study", "simulate", str(path), "--participants", "6", "--runs", "2",
                     "--json"]) == 0
        rep = json.loads(capsys.readouterr().out)
        assert rep["export_check"]["matches"] and rep["runs"] == 2
