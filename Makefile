# Quick start: `make bench` (set up + Table 2 reproduction), `make test` (set up + all tests),
# `make docs` (set up + the documentation site in site/).
# The development setup installs exactly the versions of requirements-dev.txt; `make lock` refreshes
# it from the ranges in pyproject.toml (upgrade: `make lock`, then `make test`, then commit both).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= runs/table2
LOCK := requirements-dev.txt
# The lowest versions the ranges of pyproject.toml allow, in a venv of their own.
LOWEST_VENV ?= .venv-lowest
# What both resolutions target: CPython 3.11 on Linux, torch's CPU build from pip's find-links.
# The lock names versions only: no index URL, no local path.
UV_TARGET := --all-extras --python-version 3.11 --python-platform linux --find-links /opt/wheels \
	--no-emit-find-links --no-emit-index-url
# The build-system requirements of pyproject.toml, so that the lock pins the build backend too.
BUILD_REQUIRES = $(PYTHON) -c "import tomllib; print(*tomllib.load(open('pyproject.toml', 'rb'))['build-system']['requires'], sep='\n')"
# The test command: the suite without the tests marked slow, on both cores, each test under a
# timeout (a hang fails with a traceback), the slowest listed; tests marked with one xdist_group
# (those sharing an expensive module fixture) run on one worker, so that the fixture runs once.
PYTEST := -m pytest -q -n 2 --dist loadgroup --timeout 300 --durations=15

.PHONY: setup bench test test-all test-lowest lint lock docs clean

$(VENV)/.installed: $(LOCK) pyproject.toml setup.py flexarm_env/_kernel.c flexarm_env/_kernel_count.cpp flexarm_env/_flops.h
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --no-deps -r $(LOCK)
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $@

setup: $(VENV)/.installed

# Resolve the newest versions the ranges allow, for every extra, into the lock.
lock: setup
	$(BUILD_REQUIRES) | $(VENV)/bin/uv pip compile pyproject.toml - $(UV_TARGET) --upgrade -o $(LOCK)

bench: setup
	$(VENV)/bin/flexarm table2 --out $(OUT)

# ruff (lint and format) over the tree; mypy over the packages of [tool.mypy] files in pyproject.toml.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# FLEXARM_LOCK: the locked setup, whose installed versions a test holds equal to the lock's.
test: lint
	FLEXARM_LOCK=$(LOCK) FLEXARM_REQUIRE_COMPILED=1 $(PY) $(PYTEST) -m "not slow"

test-all: lint
	FLEXARM_LOCK=$(LOCK) FLEXARM_REQUIRE_COMPILED=1 $(PY) $(PYTEST)

# The fast suite on the lowest versions that the ranges of pyproject.toml allow (not in CI).
test-lowest: setup
	rm -rf $(LOWEST_VENV)
	$(PYTHON) -m venv $(LOWEST_VENV)
	grep '^torch==' $(LOCK) > $(LOWEST_VENV)/cpu-torch.txt  # the lowest of torch==2.13.0 is PyPI's CUDA build
	$(BUILD_REQUIRES) | $(VENV)/bin/uv pip compile pyproject.toml - $(UV_TARGET) \
		--resolution lowest-direct --override $(LOWEST_VENV)/cpu-torch.txt -o $(LOWEST_VENV)/requirements.txt
	$(LOWEST_VENV)/bin/python -m pip install -q --no-deps -r $(LOWEST_VENV)/requirements.txt
	$(LOWEST_VENV)/bin/python -m pip install -q --no-deps --no-build-isolation -e .
	FLEXARM_REQUIRE_COMPILED=1 $(LOWEST_VENV)/bin/python $(PYTEST) -m "not slow"

# The documentation site, strictly: every warning (a broken reference included) is an error.
docs: setup
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) $(LOWEST_VENV) runs site .pytest_cache
