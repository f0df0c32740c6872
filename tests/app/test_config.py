from __future__ import annotations

from pathlib import Path

import pytest

from app.config import SettingsError, load_settings


def test_defaults_are_development_sqlite(monkeypatch: pytest.MonkeyPatch) -> None:
    for key in ("STRIDELAB_DATABASE_URL", "STRIDELAB_ENV", "STRIDELAB_SECRET_KEY"):
        monkeypatch.delenv(key, raising=False)
    settings = load_settings()
    assert settings.env == "development"
    assert settings.database_url == "sqlite:///var/stridelab.db"
    assert settings.media_dir == Path("var/stimuli")


def test_production_refuses_missing_secret() -> None:
    with pytest.raises(SettingsError, match="STRIDELAB_SECRET_KEY"):
        load_settings(env="production", secret_key="")


def test_malformed_value_names_the_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STRIDELAB_DB_POOL_SIZE", "many")
    with pytest.raises(SettingsError, match="STRIDELAB_DB_POOL_SIZE"):
        load_settings()
    monkeypatch.delenv("STRIDELAB_DB_POOL_SIZE")
    with pytest.raises(SettingsError, match="STRIDELAB_BASE_URL"):
        load_settings(base_url="ftp://x")
    with pytest.raises(SettingsError, match="STRIDELAB_ENV"):
        load_settings(env="staging")
    with pytest.raises(SettingsError, match="STRIDELAB_DATABASE_URL"):
        load_settings(database_url="not a url")


def test_postgres_scheme_uses_psycopg3() -> None:
    s = load_settings(database_url="postgresql://u@h/db")
    assert s.database_url == "postgresql+psycopg://u@h/db"


def test_development_secret_is_generated_once(tmp_path: Path) -> None:
    s = load_settings(var_dir=tmp_path)
    first = s.resolved_secret_key()
    assert len(first) >= 32
    assert load_settings(var_dir=tmp_path).resolved_secret_key() == first


def test_pool_defaults_to_one_on_sqlite_and_an_explicit_value_wins(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("STRIDELAB_DB_POOL_SIZE", raising=False)
    assert load_settings(database_url="sqlite:///x.db").db_pool_size == 1
    assert load_settings(database_url="postgresql://u@h/db").db_pool_size == 5
    assert load_settings(database_url="sqlite:///x.db", db_pool_size=4).db_pool_size == 4
    monkeypatch.setenv("STRIDELAB_DB_POOL_SIZE", "3")
    assert load_settings(database_url="sqlite:///x.db").db_pool_size == 3
