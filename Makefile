# Quick start: `make bench` (set up + Table 2 reproduction), `make test` (set up + all tests),
# `make docs` (set up + the documentation site in site/).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= runs/table2

.PHONY: setup bench test test-all lint docs clean

$(VENV)/.installed: pyproject.toml setup.py flexarm_env/_kernel.c
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[rl,dev,dist,docs]"
	touch $@

setup: $(VENV)/.installed

bench: setup
	$(VENV)/bin/flexarm table2 --out $(OUT)

# ruff (lint and format) over the tree; mypy over the packages of [tool.mypy] files in pyproject.toml.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# The whole suite but the tests marked slow (one-hour recordings through RLS and the EKF, ~10 min).
test: lint
	FLEXARM_REQUIRE_COMPILED=1 $(PY) -m pytest -q -n 2 -m "not slow"

test-all: lint
	FLEXARM_REQUIRE_COMPILED=1 $(PY) -m pytest -q -n 2

# The documentation site, strictly: every warning (a broken reference included) is an error.
docs: setup
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) runs site .pytest_cache
