# uwloc: every target sets itself up (a virtual environment in .venv), so a fresh clone needs
# only Python >= 3.10, pip and make.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

## The main job on its defaults: evaluate the shipped policies and the heuristics on all maps.
demo: $(STAMP)
	$(BIN)/uwloc eval

## The test suite (fast tests), one pytest worker per core (pytest-xdist; each worker runs torch
## and numpy on one thread). `make test PYTEST_ARGS="-m slow"` for the slow ones, "-n 0" for one
## process.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist worksteal $(PYTEST_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check uwloc tests scripts research

bench: $(STAMP)
	$(BIN)/python scripts/bench_env.py
	$(BIN)/python scripts/bench_collision.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .uwloc_cache
