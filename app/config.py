"""Settings: one object, read from the environment (prefix `STRIDELAB_`) and `.env`.

A malformed value fails at start with a message naming the setting. In production there is no
usable default secret: the app refuses to start without one. In development a secret is generated
once and kept under `var/` so sessions survive a restart.
"""

from __future__ import annotations

import secrets
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

REPO_ROOT = Path(__file__).resolve().parent.parent
VAR_DIR = Path("var")


class SettingsError(ValueError):
    """A setting that cannot be used; the message names it (STRIDELAB_...)."""


class Settings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="STRIDELAB_", env_file=".env", extra="ignore", validate_default=True
    )

    env: Literal["development", "production", "test"] = "development"
    database_url: str = Field(
        default="", description="SQLAlchemy URL; default sqlite:///var/stridelab.db"
    )
    media_dir: Path = Path("var/stimuli")
    secret_key: str = ""
    base_url: str = "http://127.0.0.1:8000"
    var_dir: Path = VAR_DIR
    # Default: 1 on SQLite (one writer: a larger pool only queues writers inside SQLite and
    # stretches p99 under load, bench/load.py), 5 on PostgreSQL.
    db_pool_size: int = Field(default=5, ge=1, le=200)
    db_max_overflow: int = Field(default=0, ge=0, le=200)
    sqlite_busy_timeout_ms: int = Field(default=5000, ge=0)
    # How long a request waits for a database slot (a pooled connection) before it is answered
    # 503 with Retry-After, instead of queueing without bound behind a lock or a slow query.
    db_pool_timeout_s: float = Field(default=10.0, gt=0, le=300)
    # PostgreSQL cancels any statement running longer (a request then gets a 503); 0: no limit.
    db_statement_timeout_ms: int = Field(default=15000, ge=0)
    max_event_batch: int = Field(default=200, ge=1, le=10000)
    max_body_bytes: int = Field(default=256 * 1024, ge=1024)
    login_max_failures: int = Field(default=5, ge=1)
    auto_migrate: bool = False

    @field_validator("base_url")
    @classmethod
    def _base_url(cls, value: str) -> str:
        if not value.startswith(("http://", "https://")):
            raise ValueError("must start with http:// or https://")
        return value.rstrip("/")

    @field_validator("database_url")
    @classmethod
    def _database_url(cls, value: str) -> str:
        if value and "://" not in value:
            raise ValueError(
                "must be a SQLAlchemy URL such as sqlite:///var/stridelab.db "
                "or postgresql+psycopg://user@host/db"
            )
        if value.startswith("postgresql://") or value.startswith("postgres://"):
            # psycopg 3 is the driver we ship; the bare scheme would ask for psycopg2.
            value = "postgresql+psycopg://" + value.split("://", 1)[1]
        return value

    @model_validator(mode="after")
    def _defaults(self) -> Settings:
        if not self.database_url:
            self.database_url = f"sqlite:///{self.var_dir / 'stridelab.db'}"
        if "db_pool_size" not in self.model_fields_set and self.is_sqlite:
            self.db_pool_size = 1
        if self.env == "production" and len(self.secret_key) < 32:
            raise ValueError(
                "STRIDELAB_SECRET_KEY must be set to at least 32 characters in production"
            )
        return self

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")

    @property
    def secure_cookies(self) -> bool:
        return self.base_url.startswith("https://")

    def resolved_secret_key(self) -> str:
        """The secret for signing; in development, generated once and kept under var/."""
        if self.secret_key:
            return self.secret_key
        path = self.var_dir / "secret_key"
        if path.is_file():
            return path.read_text().strip()
        self.var_dir.mkdir(parents=True, exist_ok=True)
        key = secrets.token_urlsafe(48)
        path.write_text(key)
        path.chmod(0o600)
        return key


def _explain(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = [str(p) for p in err["loc"]]
        name = "STRIDELAB_" + loc[0].upper() if loc else "settings"
        msg = err["msg"].removeprefix("Value error, ")
        parts.append(f"{name}: {msg}" if loc else msg)
    return "; ".join(parts)


def load_settings(**overrides: object) -> Settings:
    """Build Settings, turning validation failures into a SettingsError naming each setting."""
    try:
        return Settings(**overrides)  # type: ignore[arg-type]
    except ValidationError as exc:
        raise SettingsError(f"invalid settings: {_explain(exc)}") from None


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return load_settings()
