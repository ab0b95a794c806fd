# `make run`  : create .venv, install elsync (no test extra), run the main job (results under results/)
# `make test` : create .venv, install elsync with its test extra, lint and run the tests
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: run test docs bench mutate clean

$(VENV)/.created:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	touch $@

# the study needs elsync alone; the tests add their oracles (Pinocchio, python-control, UDUNITS)
$(VENV)/.installed-run: pyproject.toml $(VENV)/.created
	$(PY) -m pip install -q -e .
	touch $@

$(VENV)/.installed: pyproject.toml $(VENV)/.created
	$(PY) -m pip install -q -e '.[test]'
	touch $@

# `run` and `test` compile the sources first (what is up to date is left): an editable install
# is not compiled, and where PYTHONDONTWRITEBYTECODE is set every command compiled elsync's
# modules again, 0.1 s of each process's start
run: $(VENV)/.installed-run
	$(PY) -m compileall -q src
	$(VENV)/bin/elsync paper --out results

test: $(VENV)/.installed
	$(PY) -m compileall -q src
	$(VENV)/bin/ruff check src tests benchmarks examples
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q

# the documentation site into site/ (its code blocks are run by the tests: tests/test_docs.py)
docs: $(VENV)/.installed
	$(PY) -m pip install -q -e '.[test,docs]'
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build

bench: $(VENV)/.installed
	$(PY) benchmarks/bench_leader.py
	$(VENV)/bin/elsync bench

# mutation testing of the equations (not part of CI): benchmarks/mutation.md
mutate: $(VENV)/.installed
	$(PY) -m pip install -q -e '.[test,mutate]'
	$(PY) benchmarks/mutation.py

clean:
	rm -rf $(VENV) results mutants site
