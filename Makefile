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

# the study needs elsync alone; the tests add their oracles (Pinocchio, python-control, UDUNITS);
# the sources compiled once (an editable install is not, and where PYTHONDONTWRITEBYTECODE is set
# every command would compile them again: 0.1 s of each process's start)
$(VENV)/.installed-run: pyproject.toml $(VENV)/.created
	$(PY) -m pip install -q -e .
	$(PY) -m compileall -q src
	touch $@

$(VENV)/.installed: pyproject.toml $(VENV)/.created
	$(PY) -m pip install -q -e '.[test]'
	$(PY) -m compileall -q src
	touch $@

run: $(VENV)/.installed-run
	$(VENV)/bin/elsync paper --out results

test: $(VENV)/.installed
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
