# stridelab: `make demo` and `make test` are the two commands a new user needs.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: demo test serve lint bench validate system-deps browser clean messages

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# Mesa's software EGL for MuJoCo's renderer on machines without a GPU (Debian packages).
system-deps:
	@bash scripts/system_deps.sh render
	@bash scripts/system_deps.sh bench

browser:
	@bash scripts/system_deps.sh browser

demo: $(STAMP) system-deps
	$(BIN)/stridelab demo

serve: $(STAMP)
	$(BIN)/stridelab db upgrade
	$(BIN)/stridelab serve

test: $(STAMP) system-deps browser
	@export STRIDELAB_TEST_DATABASE_URL="$${STRIDELAB_TEST_DATABASE_URL:-$$($(BIN)/python scripts/probe_postgres.py)}"; \
	if [ -z "$$STRIDELAB_TEST_DATABASE_URL" ]; then echo "PostgreSQL not reachable on 127.0.0.1:5432: SQLite only"; fi; \
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports

# The participant pages' message catalogues (app/i18n.py): re-extract and merge.
messages: $(STAMP)
	$(BIN)/pybabel extract -F babel.cfg -k N_ -k _ --no-location --sort-output --omit-header -o app/locale/messages.pot .
	$(BIN)/pybabel update -i app/locale/messages.pot -d app/locale -D messages --no-fuzzy-matching --ignore-obsolete

bench: $(STAMP) system-deps
	$(BIN)/python bench/run_all.py

validate: $(STAMP) system-deps
	$(BIN)/python scripts/validate.py

clean:
	rm -rf $(VENV) var test-artifacts
