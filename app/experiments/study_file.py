"""The study file (TOML): a declared study that serves as its pre-registration.

`KEYS` is the one declarative table of every key: its type, default, one line of meaning and an
example. The validator here, `docs/studies.md` (written from the table by `study_keys_markdown`)
and the dashboard all read it. `parse_study` turns a file's text into a `Study`, or raises
`StudyFileError` listing every problem, each naming the key and, where it can, the line.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from app.experiments.exclusions import ExclusionRules
from app.experiments.orders import ORDERS
from app.i18n import available_languages
from simulation.core.paths import mocap_dir
from simulation.core.request import PrecomputeError, SetRequest

SLUG = re.compile(r"^[a-z0-9](?:[a-z0-9-]{0,78}[a-z0-9])?$")
NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,62}$")
SET_ID = re.compile(r"^[0-9a-f]{16}$")
TASKS = ("pick_one", "ab", "abc", "rate", "adjust", "detect")
SCHEDULES = ("all_pairs", "balanced_incomplete")
# Which block keys belong to which task (a key given for another task is an error).
TASK_KEYS: dict[str, tuple[str, ...]] = {
    "schedule": ("ab", "abc"),
    "pairs_per_participant": ("ab", "abc"),
    "rank": ("abc",),
    "scale_points": ("rate",),
    "labels": ("rate",),
    "per_screen": ("rate",),
    "start": ("adjust",),
    "confirm_after_s": ("adjust",),
    "method": ("detect",),
    "trials_per_run": ("detect",),
    "family": ("detect",),
    "slope": ("detect",),
    "lapse": ("detect",),
    "rule": ("detect",),
}
ADJUST_STARTS = ("random", "low", "high")
DETECT_METHODS = ("quest_plus", "staircase")
FAMILIES = ("weibull", "logistic", "norm_cdf")
RULES = ("2down1up", "3down1up")
DEFAULT_LABELS = ("very unnatural", "very natural")
DISPLAY_ORDERS = ("increasing", "shuffled")
CATCH_KINDS = ("instructed", "generated")
OUTCOMES = ("chosen_level", "amplitude_rad")
FIXED_EFFECTS = ("set", "block", "trial_index")
RANDOM_INTERCEPTS = ("participant",)
REQUEST_KEYS = ("runner", "mocap", "body", "noise", "injection", "seed", "levels", "duration_s",
                "fps", "size", "limit", "view", "catch", "pad_to_same_size", "style", "control")


@dataclass(frozen=True)
class Key:
    """One key of the study file: where it sits, its type, default and meaning."""

    path: str  # "slug", "recruitment.time_limit_min", "sets[].name"
    type: str  # as the docs print it
    default: Any  # REQUIRED when the key must be given
    meaning: str
    example: str
    check: Callable[[Any], str | None] = field(default=lambda _v: None, repr=False)


class _Required:
    def __repr__(self) -> str:
        return "required"


REQUIRED: Any = _Required()


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _str(pattern: re.Pattern[str] | None = None, what: str = "", max_len: int = 100_000
         ) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        if not isinstance(v, str):
            return f"must be a string, got {type(v).__name__}"
        if len(v) > max_len:
            return f"at most {max_len} characters, got {len(v)}"
        if "\x00" in v:
            return "must not contain NUL characters"
        if pattern is not None and not pattern.match(v):
            return f"must be {what}, got {v!r}"
        return None
    return check


def _choice(options: tuple[str, ...]) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        if v not in options:
            return f"must be one of {', '.join(options)}, got {v!r}"
        return None
    return check


def _int(lo: int, hi: int) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        if not _is_int(v):
            return f"must be an integer, got {v!r}"
        if not lo <= v <= hi:
            return f"must be from {lo} to {hi}, got {v}"
        return None
    return check


def _bool(v: Any) -> str | None:
    return None if isinstance(v, bool) else f"must be true or false, got {v!r}"


def _url(v: Any) -> str | None:
    if not isinstance(v, str):
        return f"must be a string, got {type(v).__name__}"
    if v == "":
        return None
    parsed = urlparse(v)
    if parsed.scheme != "https" or not parsed.netloc:
        return f"must be an https:// URL, got {v!r}"
    return None


def _fraction(v: Any) -> str | None:
    if v is None:
        return None
    if not _is_number(v) or not 0 <= v <= 1:
        return f"must be a number from 0 to 1, got {v!r}"
    return None


def _list_of(options: tuple[str, ...]) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            return f"must be a list of strings, got {v!r}"
        bad = [x for x in v if x not in options]
        if bad:
            return f"unknown entry {bad[0]!r}; known: {', '.join(options)}"
        if len(set(v)) != len(v):
            return "lists an entry twice"
        return None
    return check


def _labels(v: Any) -> str | None:
    if not isinstance(v, list) or not all(isinstance(x, str) and 0 < len(x) <= 60 for x in v):
        return f"must be a list of labels (1-60 characters each), got {v!r}"
    if len(v) < 2:
        return f"needs at least the two end labels, got {len(v)}"
    return None


def _seconds(lo: float, hi: float) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        if v is None:
            return None
        if not _is_number(v) or not lo <= v <= hi:
            return f"must be a number of seconds from {lo:g} to {hi:g}, got {v!r}"
        return None
    return check


def _number(lo: float, hi: float) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        if not _is_number(v) or not lo <= v <= hi:
            return f"must be a number from {lo:g} to {hi:g}, got {v!r}"
        return None
    return check


def _trial_names(v: Any) -> str | None:
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        return f"must be a non-empty list of set names, got {v!r}"
    return None


def _table(v: Any) -> str | None:
    return None if isinstance(v, dict) else f"must be a table, got {type(v).__name__}"


KEYS: tuple[Key, ...] = (
    Key("slug", "string [a-z0-9-]", REQUIRED, "the study's address: /e/<slug>",
        '"noise-types"', _str(SLUG, "lowercase letters, digits and inner hyphens (1-80)")),
    Key("title", "string", "", "the title participants and researchers see",
        '"Which runner looks most natural?"', _str(max_len=200)),
    Key("language", "string", "en",
        "the language of the participant pages (one with a catalogue in app/locale)",
        '"en"', lambda v: _choice(available_languages())(v)),
    Key("browser_language", "boolean", False,
        "use the browser's preferred language instead when the study has texts in it "
        "(`translations`)", "true", _bool),
    Key("translations.<language>.title", "string", "", "the title in another language "
        "(`de`: German); empty: the main title", '"Welcher Läufer wirkt am natürlichsten?"',
        _str(max_len=200)),
    Key("translations.<language>.consent", "Markdown", "", "the consent text in that language",
        '"Sie sind eingeladen..."', _str()),
    Key("translations.<language>.instructions", "Markdown", "",
        "the instructions in that language", '"Sehen Sie sich die Videos an..."', _str()),
    Key("translations.<language>.break", "Markdown", "", "the break text in that language",
        '"Machen Sie eine kurze Pause."', _str()),
    Key("translations.<language>.end", "Markdown", "", "the end text in that language",
        '"Vielen Dank!"', _str()),
    Key("display.width_px", "integer 160-1920", 480,
        "every video is shown this wide, in CSS px, to every participant (the export says so)",
        "480", _int(160, 1920)),
    Key("display.height_px", "integer 120-1440", 360, "and this high, in CSS px", "360",
        _int(120, 1440)),
    Key("display.device_gate", "boolean", False,
        "refuse phones and windows too small for the display size, before consent", "true",
        _bool),
    Key("texts.consent", "Markdown", "", "the consent page's text", '"You are invited..."',
        _str()),
    Key("texts.instructions", "Markdown", "", "shown before the first trial",
        '"Watch the videos..."', _str()),
    Key("texts.break", "Markdown", "", "shown between blocks that ask for a break",
        '"Take a short break."', _str()),
    Key("texts.end", "Markdown", "", "shown when the study is complete", '"Thank you!"', _str()),
    Key("recruitment.target_participants", "integer 1-100000", 48,
        "how many completed participants the study aims for", "48", _int(1, 100_000)),
    Key("recruitment.completion_code", "string", "", "the code shown at the end (Prolific)",
        '"C1A2B3"', _str(re.compile(r"^[A-Za-z0-9_-]{0,80}$"), "letters, digits, _ or - (0-80)")),
    Key("recruitment.redirect_url", "https URL", "", "where a participant goes when done",
        '"https://app.prolific.com/submissions/complete?cc=C1A2B3"', _url),
    Key("recruitment.time_limit_min", "integer 1-1440", 30,
        "minutes a participant has from consent to the last answer", "30", _int(1, 1440)),
    Key("sets[].name", "string [a-z0-9_-]", REQUIRED, "the set's name in this file (unique)",
        '"sine"', _str(NAME, "lowercase letters, digits, _ or - (1-63)")),
    Key("sets[].set", "set id (16 hex)", None, "an imported stimulus set by id (or `request`)",
        '"d09fb517c285f710"', _str(SET_ID, "16 lowercase hex digits")),
    Key("sets[].request", "table", None,
        "the precompute request that makes the set (or `set`): runner or mocap, noise, "
        "injection, seed, levels, duration_s, fps, size, limit, view, style, control, catch, "
        "pad_to_same_size",
        '{ runner = "male", noise = "white", injection = "sensor", seed = 1, levels = 10 }',
        _table),
    Key("blocks[].name", "string [a-z0-9_-]", REQUIRED, "the block's name (unique)", '"main"',
        _str(NAME, "lowercase letters, digits, _ or - (1-63)")),
    Key("blocks[].task", "string", "pick_one",
        "what each trial asks: pick_one (the most natural of all levels), ab (the more natural of "
        "two), abc (the most natural of three, or a ranking), rate (each video on a scale), "
        "adjust (move one video's level until it looks most natural), detect (which of two has "
        "noise added: a ladder level against level 0, chosen adaptively)",
        '"ab"', _choice(TASKS)),
    Key("blocks[].schedule", "string", "all_pairs",
        "ab and abc: which comparisons of a named set's levels a participant gets: all_pairs "
        "(every pair, for abc every triple) or balanced_incomplete (pairs_per_participant of "
        "them, each level equally often)", '"balanced_incomplete"', _choice(SCHEDULES)),
    Key("blocks[].pairs_per_participant", "integer 1-10000", None,
        "ab and abc with balanced_incomplete: comparisons (pairs, or triples for abc) per "
        "participant per named set", "30", _int(1, 10_000)),
    Key("blocks[].rank", "boolean", False,
        "abc: rank all three videos instead of picking the most natural", "true", _bool),
    Key("blocks[].scale_points", "integer 2-11", 7, "rate: points of the rating scale", "7",
        _int(2, 11)),
    Key("blocks[].labels", "list of strings", list(DEFAULT_LABELS),
        "rate: the scale's labels: its two ends, or one per point", '["unnatural", "natural"]',
        _labels),
    Key("blocks[].per_screen", "integer 1-12", 1,
        "rate: videos rated on one screen (they play together)", "2", _int(1, 12)),
    Key("blocks[].start", "string", "random",
        "adjust: the level a trial starts at: random (drawn per trial and stored), low (level 0) "
        "or high (the top level)", '"random"', _choice(ADJUST_STARTS)),
    Key("blocks[].confirm_after_s", "number 0-600", 0.0,
        "adjust: seconds from the trial's start before its final level can be confirmed", "5",
        _seconds(0.0, 600.0)),
    Key("blocks[].method", "string", "quest_plus",
        "detect: how the next level is chosen from the stored answers: quest_plus (QUEST+) or "
        "staircase (transformed up-down)", '"staircase"', _choice(DETECT_METHODS)),
    Key("blocks[].trials_per_run", "integer 5-500", 40,
        "detect: the 2AFC trials of one run (per named set)", "40", _int(5, 500)),
    Key("blocks[].family", "string", "weibull",
        "detect: the psychometric family on amplitude QUEST+ and the fits assume: weibull, "
        "logistic or norm_cdf (cumulative normal)", '"weibull"', _choice(FAMILIES)),
    Key("blocks[].slope", "number 0.5-200", 3.0,
        "detect: the stated slope (Weibull beta; logistic and norm_cdf: 1/scale in 1/rad); QUEST+ "
        "spans 0.4 to 2 "
        "times it", "3.5", _number(0.5, 200.0)),
    Key("blocks[].lapse", "number 0-0.2", 0.02,
        "detect: the stated lapse rate; QUEST+ spans 0.5 to 3 times it", "0.02",
        _number(0.0, 0.2)),
    Key("blocks[].rule", "string", "2down1up",
        "detect with staircase: 2down1up (70.7% correct) or 3down1up (79.4%)", '"3down1up"',
        _choice(RULES)),
    Key("blocks[].trials", "list of set names", REQUIRED,
        "one main trial per named set, in the file's order; a name may repeat",
        '["sine", "white", "clip", "sine"]', _trial_names),
    Key("blocks[].order", "string", "fixed", "how main trials are ordered per participant",
        '"williams"', _choice(ORDERS)),
    Key("blocks[].display_order", "string", "shuffled",
        "the order of a trial's videos: increasing level, or shuffled per trial", '"shuffled"',
        _choice(DISPLAY_ORDERS)),
    Key("blocks[].break_after", "boolean", False, "a break page after this block", "true",
        _bool),
    Key("blocks[].between", "boolean", False,
        "between participants: each participant gets one trial of the block, the least-filled "
        "of its sets (a single-trial experiment's conditions)", "true", _bool),
    Key("catch[].kind", "string", REQUIRED,
        "instructed (\"please pick video k\") or generated (a known-unnatural clip of a set)",
        '"instructed"', _choice(CATCH_KINDS)),
    Key("catch[].every", "integer 1-1000", REQUIRED,
        "a catch trial after every this many main trials", "4", _int(1, 1000)),
    Key("catch[].source", "set name", None,
        "generated: the set whose catch variant is shown (required for generated)", '"sine"',
        _str(NAME, "a set name")),
    Key("exclusions.require_all_ended", "boolean", False,
        "exclude unless every offered video was watched to its end", "true", _bool),
    Key("exclusions.max_dropped_frame_fraction", "number 0-1", None,
        "exclude when a video dropped more than this fraction of its frames", "0.1", _fraction),
    Key("exclusions.exclude_rate_changed", "boolean", False,
        "exclude when the playback rate was changed from 1", "true", _bool),
    Key("exclusions.exclude_hidden_while_playing", "boolean", False,
        "exclude when the tab was hidden while a video played", "true", _bool),
    Key("exclusions.exclude_small_display", "boolean", False,
        "exclude when a video was displayed smaller than the display size", "true", _bool),
    Key("exclusions.max_sync_drift_s", "number 0-10", None,
        "exclude a trial whose videos, played together, drifted apart by more than this",
        "0.1", _seconds(0.0, 10.0)),
    Key("exclusions.max_failed_catch", "integer 0-1000", None,
        "exclude a participant who failed more catch trials than this", "0", _int(0, 1000)),
    Key("analysis.outcome", "string", "chosen_level", "the planned model's outcome",
        '"chosen_level"', _choice(OUTCOMES)),
    Key("analysis.fixed", "list of strings", ["set"], "the planned model's fixed effects",
        '["set"]', _list_of(FIXED_EFFECTS)),
    Key("analysis.random_intercept", "string", "participant",
        "the planned model's random intercept", '"participant"', _choice(RANDOM_INTERCEPTS)),
)

KEY_BY_PATH = {k.path: k for k in KEYS}
TABLES = ("texts", "display", "recruitment", "exclusions", "analysis")
TRANSLATED = ("title", "consent", "instructions", "break", "end")
ARRAYS = ("sets", "blocks", "catch")


class StudyFileError(ValueError):
    """A study file that cannot be used: every problem, each naming its key (and line)."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = problems
        super().__init__("; ".join(problems))


@dataclass(frozen=True)
class StudySet:
    name: str
    set_id: str | None
    request: SetRequest | None


@dataclass(frozen=True)
class Block:
    name: str
    task: str
    trials: tuple[str, ...]
    order: str
    display_order: str
    break_after: bool
    between: bool = False
    schedule: str = "all_pairs"
    pairs_per_participant: int | None = None
    rank: bool = False
    scale_points: int = 7
    labels: tuple[str, ...] = DEFAULT_LABELS
    per_screen: int = 1
    start: str = "random"
    confirm_after_s: float = 0.0
    method: str = "quest_plus"
    trials_per_run: int = 40
    family: str = "weibull"
    slope: float = 3.0
    lapse: float = 0.02
    rule: str = "2down1up"


@dataclass(frozen=True)
class Catch:
    kind: str
    every: int
    source: str | None


@dataclass(frozen=True)
class Study:
    slug: str
    title: str
    language: str
    texts: dict[str, str]
    recruitment: dict[str, Any]
    display: dict[str, Any]
    sets: tuple[StudySet, ...]
    blocks: tuple[Block, ...]
    catch: tuple[Catch, ...]
    exclusions: ExclusionRules
    max_failed_catch: int | None
    analysis: dict[str, Any]
    text: str  # the file as it was given: stored with the experiment, exported with the data
    # A trial whose videos played together drifted apart by more than this (s) is left out.
    max_sync_drift_s: float | None = None
    browser_language: bool = False
    # Language -> the texts in it (title, consent, instructions, break, end; empty: built in).
    translations: dict[str, dict[str, str]] = field(default_factory=dict)

    def set_named(self, name: str) -> StudySet:
        return next(s for s in self.sets if s.name == name)


class _Lines:
    """Line numbers of a TOML text's keys: `[table]`, `[[array]]` headers and `key =` lines."""

    def __init__(self, text: str) -> None:
        self.where: dict[str, int] = {}
        section = ""
        counts: dict[str, int] = {}
        for n, raw in enumerate(text.splitlines(), start=1):
            line = raw.strip()
            if line.startswith("[["):
                name = line.strip("[] ").split("#")[0].strip()
                counts[name] = counts.get(name, -1) + 1
                section = f"{name}[{counts[name]}]"
                self.where.setdefault(section, n)
            elif line.startswith("["):
                section = line.strip("[] ").split("#")[0].strip()
                self.where.setdefault(section, n)
            elif "=" in line and not line.startswith("#"):
                key = line.split("=", 1)[0].strip().strip('"')
                self.where.setdefault(f"{section}.{key}" if section else key, n)

    def line(self, path: str) -> int | None:
        probe = path
        while probe:
            if probe in self.where:
                return self.where[probe]
            probe = probe.rsplit(".", 1)[0] if "." in probe else ""
        return None


def _generic(path: str) -> str:
    return re.sub(r"\[\d+\]", "[]", path)


def parse_study(text: str, source: str = "study file") -> Study:
    """The study of a TOML text, or StudyFileError listing every problem."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyFileError([f"{source}: not valid TOML ({exc})"]) from None
    lines = _Lines(text)
    problems: list[str] = []

    def problem(path: str, message: str) -> None:
        n = lines.line(path)
        problems.append(f"{path}{f' (line {n})' if n else ''}: {message}")

    def value(table: dict[str, Any], path: str, key: str) -> Any:
        spec = KEY_BY_PATH[_generic(path)]
        if key not in table:
            if spec.default is REQUIRED:
                problem(path, "is required")
            return None if spec.default is REQUIRED else spec.default
        found = table[key]
        error = spec.check(found)
        if error:
            problem(path, error)
            return None
        return found

    def unknown(table: dict[str, Any], prefix: str, allowed: set[str]) -> None:
        for key in table:
            if key not in allowed:
                problem(f"{prefix}{key}", f"unknown key; known here: {', '.join(sorted(allowed))}")

    top_keys = {k.path.split(".")[0].split("[")[0] for k in KEYS}
    unknown(raw, "", top_keys)
    slug = value(raw, "slug", "slug")
    title = value(raw, "title", "title")
    language = value(raw, "language", "language")
    browser_language = value(raw, "browser_language", "browser_language")
    translations = _translations(raw.get("translations", {}), language, problem)
    sections: dict[str, dict[str, Any]] = {}
    for name in TABLES:
        table = raw.get(name, {})
        if not isinstance(table, dict):
            problem(name, f"must be a table ([{name}]), got {type(table).__name__}")
            table = {}
        allowed = {k.path.split(".", 1)[1] for k in KEYS if k.path.startswith(f"{name}.")}
        unknown(table, f"{name}.", allowed)
        sections[name] = {key: value(table, f"{name}.{key}", key) for key in sorted(allowed)}

    def array(name: str) -> list[dict[str, Any]]:
        found = raw.get(name, [])
        if not isinstance(found, list) or not all(isinstance(x, dict) for x in found):
            problem(name, f"must be an array of tables ([[{name}]])")
            return []
        return found

    sets: list[StudySet] = []
    set_names: set[str] = set()
    raw_sets = array("sets")
    if not raw_sets:
        problem("sets", "a study needs at least one [[sets]] entry")
    for i, entry in enumerate(raw_sets):
        at = f"sets[{i}]"
        unknown(entry, f"{at}.", {"name", "set", "request"})
        name = value(entry, f"{at}.name", "name")
        if name in set_names:
            problem(f"{at}.name", f"names the set {name!r} twice")
        set_id = value(entry, f"{at}.set", "set")
        request = value(entry, f"{at}.request", "request")
        if (set_id is None) == (request is None) and "set" not in entry and "request" not in entry:
            problem(at, "give the set by id (`set`) or by its precompute request (`request`)")
        elif "set" in entry and "request" in entry:
            problem(at, "give either `set` or `request`, not both")
        made = _request(request, f"{at}.request", problem) if isinstance(request, dict) else None
        if name is not None:
            set_names.add(name)
            sets.append(StudySet(name=name, set_id=set_id, request=made))

    blocks: list[Block] = []
    block_names: set[str] = set()
    raw_blocks = array("blocks")
    if not raw_blocks:
        problem("blocks", "a study needs at least one [[blocks]] entry")
    for i, entry in enumerate(raw_blocks):
        at = f"blocks[{i}]"
        unknown(entry, f"{at}.", {"name", "task", "trials", "order", "display_order",
                                  "break_after", "between", *TASK_KEYS})
        name = value(entry, f"{at}.name", "name")
        if name in block_names:
            problem(f"{at}.name", f"names the block {name!r} twice")
        trials = value(entry, f"{at}.trials", "trials") or []
        for t in trials:
            if t not in set_names:
                problem(f"{at}.trials", f"names no set {t!r}; sets: {', '.join(sorted(set_names))}")
        fields_ = {k: value(entry, f"{at}.{k}", k)
                   for k in ("task", "order", "display_order", "break_after", "between")}
        if fields_["between"] and entry.get("order", "fixed") != "fixed":
            problem(f"{at}.order", "a between block gives each participant one trial: its order "
                    "is fixed")
        task_fields = _task_fields(entry, at, fields_["task"], value, problem)
        if name is not None and None not in fields_.values() and task_fields is not None:
            block_names.add(name)
            blocks.append(Block(name=name, trials=tuple(trials), **fields_, **task_fields))

    catch: list[Catch] = []
    for i, entry in enumerate(array("catch")):
        at = f"catch[{i}]"
        unknown(entry, f"{at}.", {"kind", "every", "source"})
        kind = value(entry, f"{at}.kind", "kind")
        every = value(entry, f"{at}.every", "every")
        source_name = value(entry, f"{at}.source", "source")
        if kind == "generated" and source_name is None and "source" not in entry:
            problem(f"{at}.source", "is required for a generated catch trial")
        if kind == "instructed" and "source" in entry:
            problem(f"{at}.source", "is for generated catch trials only")
        if source_name is not None and source_name not in set_names:
            problem(f"{at}.source", f"names no set {source_name!r}")
        if kind is not None and every is not None:
            catch.append(Catch(kind=kind, every=every, source=source_name))

    if problems:
        raise StudyFileError(problems)
    exclusions = dict(sections["exclusions"])
    max_failed = exclusions.pop("max_failed_catch")
    max_drift = exclusions.pop("max_sync_drift_s")
    return Study(
        slug=slug, title=title, language=language, texts=sections["texts"],
        display=sections["display"], browser_language=browser_language,
        translations=translations, recruitment=sections["recruitment"], sets=tuple(sets),
        blocks=tuple(blocks),
        catch=tuple(catch), exclusions=ExclusionRules(**exclusions), max_failed_catch=max_failed,
        max_sync_drift_s=max_drift, analysis=sections["analysis"], text=text,
    )


def _translations(found: Any, language: str | None, problem: Callable[[str, str], None]
                  ) -> dict[str, dict[str, str]]:
    """The `[translations.<language>]` tables: each a language with a catalogue other than the
    main one, each key one of TRANSLATED and a string."""
    if not isinstance(found, dict):
        problem("translations", "must be a table of languages ([translations.de])")
        return {}
    out: dict[str, dict[str, str]] = {}
    for lang, texts in found.items():
        at = f"translations.{lang}"
        if lang not in available_languages():
            problem(at, f"no catalogue for {lang!r}; languages: {', '.join(available_languages())}")
            continue
        if lang == language:
            problem(at, f"{lang!r} is the main language: its texts are in [texts] and title")
            continue
        if not isinstance(texts, dict):
            problem(at, f"must be a table ([{at}])")
            continue
        for key, text in texts.items():
            if key not in TRANSLATED:
                problem(f"{at}.{key}", f"unknown key; known here: {', '.join(TRANSLATED)}")
            else:
                error = KEY_BY_PATH[f"translations.<language>.{key}"].check(text)
                if error:
                    problem(f"{at}.{key}", error)
        out[lang] = {key: str(texts.get(key, "")) for key in TRANSLATED}
    return out


def _task_fields(entry: dict[str, Any], at: str, task: str | None,
                 value: Callable[[dict[str, Any], str, str], Any],
                 problem: Callable[[str, str], None]) -> dict[str, Any] | None:
    """A block's task keys, each checked against its task; None when one is wrong."""
    ok = True
    for key, tasks in TASK_KEYS.items():
        if key in entry and task is not None and task not in tasks:
            problem(f"{at}.{key}", f"is for task {' or '.join(tasks)} only (this block's task is "
                    f"{task})")
            ok = False
    out = {key: value(entry, f"{at}.{key}", key) for key in TASK_KEYS}
    if any(out[k] is None for k in TASK_KEYS if k != "pairs_per_participant"):
        return None
    if task in ("ab", "abc") and out["schedule"] == "balanced_incomplete" \
            and out["pairs_per_participant"] is None:
        problem(f"{at}.pairs_per_participant", "is required with schedule "
                "\"balanced_incomplete\"")
        ok = False
    if "pairs_per_participant" in entry and out["schedule"] == "all_pairs":
        problem(f"{at}.pairs_per_participant", "is for schedule \"balanced_incomplete\" only "
                "(all_pairs gives every comparison)")
        ok = False
    labels = out["labels"]
    if len(labels) not in (2, out["scale_points"]):
        problem(f"{at}.labels", f"give the two end labels or one per point "
                f"({out['scale_points']}), got {len(labels)}")
        ok = False
    if "rule" in entry and out["method"] != "staircase":
        problem(f"{at}.rule", "is for method \"staircase\" only")
        ok = False
    if entry.get("between") and task not in (None, "pick_one"):
        problem(f"{at}.between", "a between block's one trial is a pick_one trial")
        ok = False
    out["labels"] = tuple(labels)
    return out if ok else None


def _request(raw: dict[str, Any], at: str, problem: Callable[[str, str], None]
             ) -> SetRequest | None:
    """A set's precompute request, validated by the precompute's own rules."""
    bad = [k for k in raw if k not in REQUEST_KEYS]
    for key in bad:
        problem(f"{at}.{key}", f"unknown key; known here: {', '.join(REQUEST_KEYS)}")
    if bad:
        return None
    values = dict(raw)
    if "size" in values:
        size = str(values.pop("size"))
        match = re.fullmatch(r"(\d+)x(\d+)", size)
        if not match:
            problem(f"{at}.size", f"must be WIDTHxHEIGHT, got {size!r}")
            return None
        values["width"], values["height"] = int(match.group(1)), int(match.group(2))
    if "mocap" in values:
        values["mocap"] = _clip_path(str(values["mocap"]))
    try:
        return SetRequest(**values).validated()
    except (PrecomputeError, TypeError) as exc:
        key = str(exc).split(":", 1)[0].strip()
        key = key if key in REQUEST_KEYS else ""
        problem(f"{at}.{key}" if key else at, str(exc))
        return None


def _clip_path(name: str) -> Path:
    """A clip by name in the mocap folder (`09_01`), or a path to a BVH file."""
    path = Path(name)
    if path.suffix.lower() != ".bvh" and path.parent == Path("."):
        return mocap_dir() / f"{name}.bvh"
    return path


def study_keys_markdown() -> str:
    """The keys table of docs/studies.md, written from KEYS."""
    rows = ["| key | type | default | meaning | example |", "|---|---|---|---|---|"]
    for k in KEYS:
        default = "required" if k.default is REQUIRED else (
            "none" if k.default is None else f"`{_toml_value(k.default)}`")
        rows.append(f"| `{k.path}` | {k.type} | {default} | {k.meaning} | `{k.example}` |")
    return "\n".join(rows) + "\n"


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


