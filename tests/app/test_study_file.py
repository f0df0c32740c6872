"""The study file: every key of the declarative table is validated with a message naming it (and
its line); a good file parses into its study; docs/studies.md carries the table."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from app.experiments.study_file import (
    KEYS,
    REQUIRED,
    StudyFileError,
    parse_study,
    study_keys_markdown,
)
from simulation.core.paths import REPO_DIR

GOOD: dict[str, Any] = {
    "slug": "noise-types",
    "title": "Which runner looks most natural?",
    "language": "en",
    "browser_language": True,
    "translations": {"de": {"title": "Welcher Läufer?", "consent": "Sie sind eingeladen.",
                            "instructions": "Sehen Sie alle an.", "break": "Pause.",
                            "end": "Danke."}},
    "display": {"width_px": 480, "height_px": 360, "device_gate": True},
    "texts": {"consent": "You are invited.", "instructions": "Watch them all.",
              "break": "Take a break.", "end": "Thank you."},
    "recruitment": {"target_participants": 48, "completion_code": "C1A2B3",
                    "redirect_url": "https://app.prolific.com/submissions/complete?cc=C1A2B3",
                    "time_limit_min": 30},
    "sets": [
        {"name": "sine", "set": "0123456789abcdef"},
        {"name": "white", "request": {"runner": "male", "noise": "white", "injection": "sensor",
                                      "seed": 1, "levels": 10}},
        {"name": "clip", "request": {"mocap": "09_01", "noise": "in_phase_sine",
                                     "injection": "kinematic", "seed": 1, "levels": 10}},
    ],
    "blocks": [
        {"name": "main", "task": "pick_one", "trials": ["sine", "white", "clip", "sine"],
         "order": "williams", "display_order": "shuffled", "break_after": True},
        {"name": "second", "trials": ["white", "clip"], "order": "latin_square"},
    ],
    "catch": [{"kind": "instructed", "every": 4}, {"kind": "generated", "source": "sine",
                                                   "every": 8}],
    "exclusions": {"require_all_ended": True, "max_dropped_frame_fraction": 0.1,
                   "exclude_rate_changed": True, "exclude_hidden_while_playing": False,
                   "exclude_small_display": False, "max_failed_catch": 0},
    "analysis": {"outcome": "chosen_level", "fixed": ["set"], "random_intercept": "participant"},
}

# One malformed value per key of the table (every key must have one: a new key needs a case).
BAD: dict[str, Any] = {
    "slug": "Bad Slug!", "title": 12, "language": "xx", "browser_language": "yes",
    "translations.<language>.title": 3, "translations.<language>.consent": ["a"],
    "translations.<language>.instructions": 1.5, "translations.<language>.break": True,
    "translations.<language>.end": {"a": 1},
    "display.width_px": 100, "display.height_px": 5000, "display.device_gate": "on",
    "texts.consent": 3, "texts.instructions": ["a"], "texts.break": 1.5, "texts.end": True,
    "recruitment.target_participants": 0, "recruitment.completion_code": "no spaces",
    "recruitment.redirect_url": "http://insecure.example", "recruitment.time_limit_min": 5000,
    "sets[].name": "Sine", "sets[].set": "xyz", "sets[].request": "male",
    "blocks[].name": "", "blocks[].task": "sort", "blocks[].trials": [],
    "blocks[].schedule": "some_pairs", "blocks[].pairs_per_participant": 0,
    "blocks[].rank": "yes", "blocks[].scale_points": 1, "blocks[].labels": ["only one"],
    "blocks[].per_screen": 0, "exclusions.max_sync_drift_s": -0.1,
    "blocks[].start": "middle", "blocks[].confirm_after_s": -1,
    "blocks[].method": "psi", "blocks[].trials_per_run": 2, "blocks[].family": "gumbel",
    "blocks[].slope": 0, "blocks[].lapse": 0.5, "blocks[].rule": "1down1up",
    "blocks[].order": "balanced", "blocks[].display_order": "sorted",
    "blocks[].break_after": "yes", "blocks[].between": 1,
    "catch[].kind": "trick", "catch[].every": 0, "catch[].source": "Sine",
    "exclusions.require_all_ended": "yes", "exclusions.max_dropped_frame_fraction": 2.0,
    "exclusions.exclude_rate_changed": 1, "exclusions.exclude_hidden_while_playing": "no",
    "exclusions.exclude_small_display": "null", "exclusions.max_failed_catch": -1,
    "analysis.outcome": "speed", "analysis.fixed": ["colour"],
    "analysis.random_intercept": "set",
}


def _with(path: str, value: Any) -> dict[str, Any]:
    doc = copy.deepcopy(GOOD)
    parts = path.replace("[]", "").replace("<language>", "de").split(".")
    target: Any = doc
    for part in parts[:-1]:
        target = target[part]
        if isinstance(target, list):
            target = target[0]
    target[parts[-1]] = value
    return doc


def test_the_good_file_parses():
    study = parse_study(tomli_w.dumps(GOOD))
    assert study.slug == "noise-types" and [b.name for b in study.blocks] == ["main", "second"]
    assert study.blocks[0].trials == ("sine", "white", "clip", "sine")
    assert study.set_named("white").request.runner == "male"
    assert study.set_named("clip").request.mocap.name == "09_01.bvh"
    assert study.exclusions.require_all_ended and study.max_failed_catch == 0
    assert study.recruitment["time_limit_min"] == 30


def test_translations_name_a_catalogue_language_other_than_the_main_one():
    study = parse_study(tomli_w.dumps(GOOD))
    assert study.translations["de"]["consent"] == "Sie sind eingeladen."
    assert study.display == {"device_gate": True, "height_px": 360, "width_px": 480}
    assert study.browser_language is True
    for change, named, says in (
        ({"fr": {"title": "Quel coureur ?"}}, "translations.fr", "no catalogue"),
        ({"en": {"title": "Again"}}, "translations.en", "main language"),
        ({"de": {"farewell": "Tschüss"}}, "translations.de.farewell", "unknown key"),
        ({"de": "Hallo"}, "translations.de", "must be a table"),
    ):
        doc = copy.deepcopy(GOOD)
        doc["translations"] = change
        with pytest.raises(StudyFileError) as caught:
            parse_study(tomli_w.dumps(doc))
        assert any(p.startswith(named) and says in p for p in caught.value.problems), (
            caught.value.problems)


def test_every_key_has_a_malformed_case():
    assert set(BAD) == {k.path for k in KEYS}


@pytest.mark.parametrize("path", [k.path for k in KEYS])
def test_each_malformed_key_is_rejected_naming_it(path):
    text = tomli_w.dumps(_with(path, BAD[path]))
    with pytest.raises(StudyFileError) as caught:
        parse_study(text)
    named = path.replace("[]", "[0]").replace("<language>", "de")
    assert any(p.startswith(named) for p in caught.value.problems), caught.value.problems


@pytest.mark.parametrize("path", [k.path for k in KEYS if k.default is REQUIRED])
def test_each_required_key_is_named_when_missing(path):
    doc = copy.deepcopy(GOOD)
    parts = path.replace("[]", "").split(".")
    target: Any = doc
    for part in parts[:-1]:
        target = target[part][0] if isinstance(target[part], list) else target[part]
    del target[parts[-1]]
    with pytest.raises(StudyFileError, match=r"is required"):
        parse_study(tomli_w.dumps(doc))


def test_problems_name_the_line_and_cross_references():
    doc = copy.deepcopy(GOOD)
    doc["blocks"][1]["trials"] = ["white", "nope"]
    doc["catch"][1]["source"] = "missing"
    doc["sets"].append({"name": "sine", "set": "0123456789abcdef"})
    doc["extra"] = 1
    text = tomli_w.dumps(doc)
    with pytest.raises(StudyFileError) as caught:
        parse_study(text)
    problems = caught.value.problems
    assert any(p.startswith("blocks[1].trials (line ") and "'nope'" in p for p in problems)
    assert any(p.startswith("catch[1].source") and "'missing'" in p for p in problems)
    assert any(p.startswith("sets[3].name") and "twice" in p for p in problems)
    assert any(p.startswith("extra (line ") and "unknown key" in p for p in problems)
    line = int(next(p for p in problems if p.startswith("extra")).split("line ")[1].split(")")[0])
    assert text.splitlines()[line - 1].startswith("extra")


def test_a_request_is_checked_by_the_precompute_rules():
    doc = copy.deepcopy(GOOD)
    doc["sets"][1]["request"]["levels"] = 1
    doc["sets"][2]["request"]["colour"] = "red"
    with pytest.raises(StudyFileError) as caught:
        parse_study(tomli_w.dumps(doc))
    assert any(p.startswith("sets[1].request.levels") and "at least 2" in p
               for p in caught.value.problems)
    assert any(p.startswith("sets[2].request.colour") for p in caught.value.problems)


def test_not_toml_and_empty_files_are_clear_errors():
    with pytest.raises(StudyFileError, match="not valid TOML"):
        parse_study("slug = ")
    with pytest.raises(StudyFileError) as caught:
        parse_study("")
    assert {p.split(":")[0] for p in caught.value.problems} >= {"slug", "sets", "blocks"}


def test_docs_carry_the_keys_table():
    doc = (REPO_DIR / "docs" / "studies.md").read_text()
    assert study_keys_markdown() in doc, "rewrite the table: `stridelab study keys`"
    assert Path(REPO_DIR / "docs" / "studies.md").is_file()


def test_study_check_prints_the_plan_or_every_problem(tmp_path, capsys):
    from app.cli import main

    good = tmp_path / "study.toml"
    good.write_text(tomli_w.dumps(GOOD))
    assert main(["study", "check", str(good), "--media", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "trials per participant: 7 (6 main, 1 catch)" in out, out
    assert "order table (4 rows; balance holds over multiples of 4 participants)" in out
    assert "    0: sine, white, sine, clip" in out
    assert f"set sine: set 0123456789abcdef is not in {tmp_path}" in out
    assert "expected time: unknown until every set is built" in out
    bad = tmp_path / "bad.toml"
    bad.write_text(tomli_w.dumps(_with("recruitment.time_limit_min", 5000)))
    assert main(["study", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "recruitment.time_limit_min (line " in err and "from 1 to 1440" in err
    assert main(["study", "check", str(tmp_path / "missing.toml")]) == 2
    assert "no such study file" in capsys.readouterr().err
    assert main(["study", "keys"]) == 0
    assert capsys.readouterr().out == study_keys_markdown()
