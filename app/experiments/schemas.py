"""The experiment service's inputs and errors: the editable settings of an experiment and of a
condition (forms and API alike), the slug rule, and the error a bad operation raises."""

from __future__ import annotations

import re
from typing import Any

from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from app.experiments.exclusions import ExclusionRules
from app.i18n import DEFAULT_LANGUAGE, available_languages
from app.models.experiment import DISPLAY_ORDERS

SLUG_RE = re.compile(r"^[a-z0-9][a-z0-9-]{0,78}[a-z0-9]$|^[a-z0-9]$")
# Path words under /admin/experiments/ that a slug would shadow.
RESERVED_SLUGS = frozenset({"new"})
# Designs the participant flow implements today; `ab` and `abc` exist in the model for later.
SUPPORTED_DESIGNS = ("pick_one",)

# The settings whose change, once the experiment has been opened, makes a new version.
VERSIONED_FIELDS = (
    "title",
    "consent_text",
    "instructions_text",
    "design",
    "display_order",
    "label_base",
    "assignment_timeout_min",
    "completion_code",
    "redirect_url",
    "exclude_experiments",
    "exclusion_rules",
    "display_width_px",
    "display_height_px",
    "device_gate",
    "language",
    "browser_language",
    "translations",
)


class ExperimentServiceError(ValueError):
    """A bad experiment operation; the message names the field."""


def _no_nul(value: Any, name: str) -> Any:
    """Text fields may not hold NUL characters (PostgreSQL cannot store them)."""
    if isinstance(value, str) and "\x00" in value:
        raise ValueError(f"{name} must not contain NUL characters")
    if isinstance(value, list):
        for item in value:
            _no_nul(item, name)
    return value


class TextsInput(BaseModel):
    """An experiment's participant texts in one more language (empty: the built-in text of that
    language's catalogue, as for the main language)."""

    model_config = {"extra": "forbid"}

    title: str = Field(default="", max_length=200)
    consent_text: str = Field(default="", max_length=50_000)
    instructions_text: str = Field(default="", max_length=50_000)

    @field_validator("*", mode="before")
    @classmethod
    def _text(cls, value: Any, info: Any) -> Any:
        return _no_nul(value, info.field_name)


class ExperimentInput(BaseModel):
    """The editable settings of an experiment (forms and API alike)."""

    model_config = {"extra": "forbid"}

    title: str = Field(min_length=1, max_length=200)
    slug: str = Field(min_length=1, max_length=80)
    consent_text: str = Field(default="", max_length=50_000)
    instructions_text: str = Field(default="", max_length=50_000)
    design: str = "pick_one"
    display_order: str = "increasing"
    label_base: int = Field(default=0, ge=0, le=1)
    assignment_timeout_min: int = Field(default=30, ge=1, le=24 * 60)
    completion_code: str = Field(default="", max_length=80)
    redirect_url: str = Field(default="", max_length=500)
    exclude_experiments: list[str] = Field(default_factory=list)
    exclusion_rules: ExclusionRules = Field(default_factory=ExclusionRules)
    display_width_px: int = Field(default=480, ge=160, le=1920)
    display_height_px: int = Field(default=360, ge=120, le=1440)
    device_gate: bool = False
    language: str = DEFAULT_LANGUAGE
    browser_language: bool = False
    translations: dict[str, TextsInput] = Field(default_factory=dict)

    @field_validator("*", mode="before")
    @classmethod
    def _text(cls, value: Any, info: Any) -> Any:
        return _no_nul(value, info.field_name)

    @field_validator("slug")
    @classmethod
    def _slug(cls, value: str) -> str:
        if not SLUG_RE.match(value):
            raise ValueError("use lower-case letters, digits and hyphens (e.g. male-seed-1)")
        if value in RESERVED_SLUGS:
            raise ValueError(f"{value!r} is reserved; choose another slug")
        return value

    @field_validator("design")
    @classmethod
    def _design(cls, value: str) -> str:
        if value not in SUPPORTED_DESIGNS:
            raise ValueError(f"must be one of {', '.join(SUPPORTED_DESIGNS)}")
        return value

    @field_validator("display_order")
    @classmethod
    def _order(cls, value: str) -> str:
        if value not in DISPLAY_ORDERS:
            raise ValueError(f"must be one of {', '.join(DISPLAY_ORDERS)}")
        return value

    @field_validator("redirect_url")
    @classmethod
    def _redirect(cls, value: str) -> str:
        if value and not value.startswith("https://"):
            raise ValueError("must be empty or start with https://")
        return value

    @field_validator("exclude_experiments")
    @classmethod
    def _excluded(cls, value: list[str]) -> list[str]:
        for slug in value:
            if not SLUG_RE.match(slug):
                raise ValueError(f"{slug!r} is not an experiment slug")
        return sorted(set(value))

    @field_validator("language")
    @classmethod
    def _language(cls, value: str) -> str:
        if value not in available_languages():
            raise ValueError(f"must be one of {', '.join(available_languages())}")
        return value

    @field_validator("translations")
    @classmethod
    def _translations(cls, value: dict[str, TextsInput]) -> dict[str, TextsInput]:
        for language in value:
            if language not in available_languages():
                raise ValueError(f"{language!r}: a language with a catalogue, one of "
                                 f"{', '.join(available_languages())}")
        return value

    @model_validator(mode="after")
    def _no_translation_of_the_main_language(self) -> ExperimentInput:
        if self.language in self.translations:
            raise ValueError(f"translations: {self.language!r} is the main language; its texts "
                             "are the experiment's own")
        return self

    @classmethod
    def blank_values(cls) -> dict[str, Any]:
        """The values of an empty new-experiment form: every default, no title or slug."""
        return cls(title="x", slug="x").model_dump() | {"title": "", "slug": ""}


class ConditionInput(BaseModel):
    model_config = {"extra": "forbid"}

    stimulus_set_id: str = Field(pattern=r"^[0-9a-f]{16}$")
    label: str = Field(default="", max_length=120)
    target_n: int = Field(default=10, ge=1, le=100_000)

    @field_validator("*", mode="before")
    @classmethod
    def _text(cls, value: Any, info: Any) -> Any:
        return _no_nul(value, info.field_name)


def explain(exc: ValidationError) -> dict[str, str]:
    """Field name -> message, for forms and 422 bodies."""
    out: dict[str, str] = {}
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "input"
        out[loc] = err["msg"].removeprefix("Value error, ")
    return out


def service_error_fields(exc: ExperimentServiceError) -> dict[str, str]:
    """The error as field -> message ("slug: taken" -> {"slug": "taken"}), for forms and 422
    bodies."""
    field, _, msg = str(exc).partition(": ")
    return {field: msg or str(exc)}
