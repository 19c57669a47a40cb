# Everything a new machine needs lives here: `make test` builds .venv from nothing.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test test-all lint bench train clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip

# torch first: pip then takes the CPU wheel on disk instead of downloading a CUDA build.
$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

test-all: $(STAMP)
	$(PY) -m pytest -m ''

lint: $(STAMP)
	$(VENV)/bin/ruff check mrta tests benchmarks scripts

bench: $(STAMP)
	$(PY) benchmarks/bench_env.py

train: $(STAMP)
	$(PY) scripts/train.py $(ARGS)

clean:
	rm -rf $(VENV) .pytest_cache
