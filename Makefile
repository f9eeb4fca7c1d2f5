# flexdrake: every target installs what it needs into .venv/ first (scripts/bootstrap.sh).
VENV := .venv
PY := $(VENV)/bin/python
JOBS ?= 2

.PHONY: demo test test-all lint format bench venv clean

venv:
	@bash scripts/bootstrap.sh

demo: venv
	$(PY) examples/main_job.py

test: venv lint
	$(PY) -m pytest -q -m "not slow" -n $(JOBS)

test-all: venv lint
	$(PY) -m pytest -q -n $(JOBS)

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: venv
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: venv
	@for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf results .pytest_cache
