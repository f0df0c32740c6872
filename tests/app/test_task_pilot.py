"""The comparison-task schedules and pilot: balanced schedules keep every level equally often and
alternate sides; latent observers through the HTTP flow give an `ab` scale that follows their
true curve and agrees with their pick-one scale, with the export equal to their answers; direct
runs replay the same design in seconds (the 100-study coverage check is `make validate`)."""

from __future__ import annotations

import json
from collections import Counter
from itertools import combinations

import numpy as np
import pytest
import tomli_w

from app.cli import main
from app.experiments.pair_schedules import (
    level_counts,
    n_triples,
    pair_schedule,
    rating_screens,
    screens_per_set,
    triple_schedule,
)
from app.experiments.studies import study_plan
from app.experiments.study_file import parse_study
from app.pilot.latent import LatentSpec, parse_latent
from app.pilot.observers import parse_observer
from app.pilot.service import PilotConfig, run_pilot
from app.pilot.tasks import task_pilot
from tests.support.sets import build_set

SPEC = LatentSpec(mean=3.0, between_sd=1.0, width=3.0)


def _study(set_id: str, pick_one: int = 3, pairs: int = 30) -> str:
    blocks = [{"name": "pairs", "task": "ab", "trials": ["sine"],
               "schedule": "balanced_incomplete", "pairs_per_participant": pairs}]
    if pick_one:
        blocks.append({"name": "pick", "trials": ["sine"] * pick_one})
    return tomli_w.dumps({"slug": "pilot-tasks", "texts": {"consent": "Simulated."},
                          "sets": [{"name": "sine", "set": set_id}], "blocks": blocks})


def test_balanced_schedules_keep_levels_equal_and_alternate_sides() -> None:
    rng = np.random.default_rng(4)
    for k in (1, 7, 30, 45):
        pairs = pair_schedule("balanced_incomplete", 10, participant_number=0, rng=rng,
                              pairs_per_participant=k)
        counts = level_counts(pairs, 10)
        assert len(pairs) == k and len({tuple(sorted(p)) for p in pairs}) == k
        assert counts.max() - counts.min() <= 1 and counts.sum() == 2 * k
    with pytest.raises(ValueError, match="pairs_per_participant"):
        pair_schedule("balanced_incomplete", 10, participant_number=0, rng=rng,
                      pairs_per_participant=46)
    # Over participants every pair is shown both ways equally often.
    sides = Counter()
    for m in range(4):
        for left, right in pair_schedule("all_pairs", 5, participant_number=m, rng=rng):
            sides[(left, right)] += 1
    assert all(sides[(a, b)] == sides[(b, a)] == 2 for a, b in combinations(range(5), 2))
    triples = triple_schedule("balanced_incomplete", 10, participant_number=1, rng=rng,
                              triples_per_participant=20)
    counts = np.bincount([k for t in triples for k in t], minlength=10)
    assert len({tuple(sorted(t)) for t in triples}) == 20 and counts.max() - counts.min() <= 1
    assert len(triple_schedule("all_pairs", 6, participant_number=0, rng=rng)) == n_triples(6)
    positions = Counter()
    for m in range(6):
        for t in triple_schedule("all_pairs", 4, participant_number=m, rng=rng):
            positions.update((level, place) for place, level in enumerate(t))
    assert len(set(positions.values())) == 1  # every level at every place equally often
    screens = rating_screens(7, 3, rng)
    assert [len(s) for s in screens] == [3, 3, 1]
    assert sorted(k for s in screens for k in s) == list(range(7))
    assert screens_per_set("rate", 7, per_screen=3) == 3
    assert screens_per_set("ab", 10) == 45 and screens_per_set("abc", 10) == 120


def test_latent_observers_through_http_follow_their_curve(settings) -> None:  # noqa: ANN001
    folder = build_set(settings.media_dir, n_levels=10, n_frames=4, tag="tasks")
    study = parse_study(_study(folder.name))
    rep = run_pilot(study, {"sine": folder}, settings.media_dir,
                    PilotConfig(16, parse_observer(""), runs=3, seed=2, latent=SPEC,
                                resamples=200))
    check = rep["export_check"]
    assert check["matches"] and check["answers"] == 16 * (30 + 3)
    scales = {s["design"]: s for s in rep["http_run"]["scales"]}
    # 16 observers (the 40-observer check is make validate): the far levels, all nearly never
    # preferred, are ordered by chance, which caps the rank correlation.
    assert scales["ab"]["spearman_truth"] >= 0.85
    agreement = rep["http_run"]["agreement"][0]
    assert {agreement["a"], agreement["b"]} == {"ab", "pick_one"}
    assert agreement["spearman"] >= 0.7
    direct = {s["design"]: s for s in rep["direct_runs"]["scales"]}
    assert direct["ab"]["of"] == 2 and direct["ab"]["spearman_truth_min"] >= 0.85


def test_direct_runs_estimate_the_best_level() -> None:
    plan = study_plan(parse_study(_study("0" * 16, pick_one=0)), {"sine": "0" * 16})
    rep = task_pilot(plan, {"0" * 16: 10}, SPEC, 40, runs=5, seed=7, resamples=200,
                     sets={"sine": {"set_id": "0" * 16, "n_levels": 10,
                                    "amplitudes_rad_p2p": [0.1 * k for k in range(10)]}})
    (ab,) = rep["scales"]
    assert ab["of"] == 5 and ab["covered"] >= 4
    assert ab["spearman_truth_median"] >= 0.95


def test_latent_spec_and_command_errors(settings, monkeypatch, capsys, tmp_path) -> None:  # noqa: ANN001
    assert parse_latent("mean=2,width=4") == LatentSpec(mean=2.0, width=4.0)
    for bad, message in (("width=0", "width"), ("depth=1", "unknown key"), ("mean=x", "mean")):
        with pytest.raises(ValueError, match=message):
            parse_latent(bad)
    folder = build_set(settings.media_dir, n_levels=4, n_frames=4, tag="cmd")
    path = tmp_path / "study.toml"
    path.write_text(_study(folder.name, pairs=3))
    monkeypatch.setenv("STRIDELAB_MEDIA_DIR", str(settings.media_dir))
    monkeypatch.setenv("STRIDELAB_VAR_DIR", str(settings.var_dir))
    # A comparison study needs latent observers.
    assert main(["study", "simulate", str(path), "--participants", "4"]) == 2
    assert "latent" in capsys.readouterr().err
    assert main(["study", "simulate", str(path), "--participants", "4", "--observer",
                 "latent:width=-1"]) == 2
    assert "width" in capsys.readouterr().err
    assert main(["study", "simulate", str(path), "--participants", "4", "--runs", "2",
                 "--resamples", "100", "--observer", "latent:mean=1,width=2", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["export_check"]["matches"] and rep["direct_runs"]["runs"] == 1


def test_seeded_tokens_repeat_for_a_seed_and_only_inside_the_block() -> None:
    from app.participation.assignment import new_token, seeded_tokens, token_looks_valid

    with seeded_tokens(5):
        first = [new_token() for _ in range(3)]
    with seeded_tokens(5):
        again = [new_token() for _ in range(3)]
    with seeded_tokens(6):
        other = new_token()
    assert first == again and len(set(first)) == 3 and other not in first
    assert all(token_looks_valid(t) for t in first)
    # Outside the block the tokens are secret again.
    assert new_token() not in first and new_token() != new_token()
