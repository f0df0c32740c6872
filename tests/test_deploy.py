"""docker-compose.yml and the Dockerfile are wired correctly (no Docker engine runs here)."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from app.config import load_settings

ROOT = Path(__file__).resolve().parent.parent


def test_compose_wiring() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    db, app = services["db"], services["app"]
    assert db["image"].startswith("postgres:")
    assert "pg_isready" in " ".join(db["healthcheck"]["test"])
    assert app["depends_on"]["db"]["condition"] == "service_healthy"
    env = app["environment"]
    assert env["STRIDELAB_ENV"] == "production"
    url = env["STRIDELAB_DATABASE_URL"]
    assert url.startswith("postgresql+psycopg://") and "@db:5432/" in url
    # The app's database name and user match what the db service creates.
    assert url.endswith("/" + db["environment"]["POSTGRES_DB"])
    assert f"//{db['environment']['POSTGRES_USER']}:" in url
    assert "STRIDELAB_SECRET_KEY" in env
    command = " ".join(app["command"])
    assert command.index("stridelab db upgrade") < command.index("stridelab serve")
    assert "--host 0.0.0.0" in command
    assert app["ports"] == ["8000:8000"]
    assert any(v.startswith("media:") for v in app["volumes"])
    assert set(compose["volumes"]) >= {"pgdata", "media"}
    assert app["build"] == "."


def test_compose_settings_are_valid() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    env = dict(compose["services"]["app"]["environment"])
    overrides = {
        "env": env["STRIDELAB_ENV"],
        "database_url": env["STRIDELAB_DATABASE_URL"].replace("${POSTGRES_PASSWORD}", "pw"),
        "secret_key": "s" * 40,
        "db_pool_size": int(env["STRIDELAB_DB_POOL_SIZE"]),
        "db_max_overflow": int(env["STRIDELAB_DB_MAX_OVERFLOW"]),
    }
    settings = load_settings(**overrides)
    assert settings.database_url.startswith("postgresql+psycopg://stridelab:pw@db:5432/")


def test_dockerfile_copies_what_the_app_needs() -> None:
    text = (ROOT / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11", text, re.M)
    for folder in ("app", "simulation", "static", "migrations"):
        assert re.search(rf"^COPY {folder} ", text, re.M), folder
    assert "EXPOSE 8000" in text
    assert "stridelab db upgrade" in text
