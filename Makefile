# Two commands do all the setup: `make demo` and `make test`. Each creates .venv when it is
# missing and installs the project into it; the stamp file makes a second run install nothing.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.oc_drake-installed

.PHONY: demo test test-slow lint install clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/oc-drake demo

test: $(STAMP) lint
	$(PY) -m pytest -m "not slow" -q

test-slow: $(STAMP)
	$(PY) -m pytest -m slow -q || test $$? -eq 5  # exit 5: no slow tests collected

lint: $(STAMP)
	$(PY) -m ruff check oc_drake train tests benchmarks
	$(PY) -m ruff format --check --quiet oc_drake train tests benchmarks
	$(PY) -m mypy oc_drake train

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
