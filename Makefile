# `make run`  : create .venv, install elsync, run the main job (results under results/)
# `make test` : create .venv, install elsync with its test extra, lint and run the tests
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: run test bench mutate clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $@

run: $(VENV)/.installed
	$(VENV)/bin/elsync paper --out results

test: $(VENV)/.installed
	$(VENV)/bin/ruff check src tests benchmarks examples
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q

bench: $(VENV)/.installed
	$(PY) benchmarks/bench_leader.py
	$(VENV)/bin/elsync bench

# mutation testing of the equations (not part of CI): benchmarks/mutation.md
mutate: $(VENV)/.installed
	$(PY) -m pip install -q -e '.[test,mutate]'
	$(PY) benchmarks/mutation.py

clean:
	rm -rf $(VENV) results mutants
