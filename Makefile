# `make run` and `make test` are the two commands README quotes; each sets itself up.
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: install install-test run test lint bench services

install:
	bash scripts/install.sh

install-test:
	bash scripts/install.sh --test

services:
	bash scripts/services.sh

run: install
	$(VENV)/bin/bbt serve

test: install-test services
	$(PY) -m pytest -q

lint: install-test
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy app worker

bench: install-test services
	$(PY) bench/bench_analyze.py
	$(PY) bench/bench_calibration.py
	$(PY) bench/bench_reference.py
	$(PY) bench/bench_web.py
