# Two entry points: `make reproduce` (the paper's experiments) and `make test`.
# Each creates a local virtual environment with everything it needs on first use.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= results

.PHONY: reproduce test test-fast test-slow bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	$(BIN)/python -m tdeadrc.paper.warmup
	touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/tdeadrc reproduce --out $(OUT)

test: test-fast test-slow

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_loop.py
	$(BIN)/python benchmarks/bench_reproduce.py

clean:
	rm -rf $(VENV) $(OUT) build src/*.egg-info
