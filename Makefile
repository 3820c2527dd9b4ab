# Two commands set everything up on a fresh machine:
#   make trials   create .venv if missing, install, run the closed-loop hit trials
#   make test     the same set-up, then the test suite, ruff and mypy
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
export MUJOCO_GL ?= egl

.PHONY: trials test lint typecheck install clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,campaign]'
	touch $(STAMP)

trials: $(STAMP)
	$(VENV)/bin/ttbot trials --workers 2 --report reports/trials

test: $(STAMP)
	$(PY) -m pytest -q
	$(MAKE) --no-print-directory lint typecheck

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
