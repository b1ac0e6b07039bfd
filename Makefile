# Two entry points: `make reproduce` (the paper's experiments) and `make test`.
# Each creates a local virtual environment with everything it needs on first use.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= results
# test processes (pytest-xdist): `auto` is one per CPU; JOBS=0 runs in this process.  The
# tests of one module go to one process (loadscope), so a module's fixtures (a Dask
# cluster, C builds, compiled loops) are set up once, not once per process.
JOBS   ?= auto
PYTEST := $(BIN)/python -m pytest -n $(JOBS) --dist loadscope --durations=20

.PHONY: reproduce test test-fast test-slow coverage dist-check bench docs clean

$(STAMP): pyproject.toml
	@echo "==> creating the virtual environment $(VENV) with $(PYTHON)"
	$(PYTHON) -m venv $(VENV)
	@echo "==> installing tdeadrc (editable) with numpy, scipy, numba, matplotlib, python-control,"
	@echo "    pydantic, sympy and the test tools (pytest, xdist, coverage, hypothesis, dask, pymoo,"
	@echo "    pandas, build, panel, playwright); the first install takes a few minutes, pip lists each package"
	$(BIN)/python -m pip install --disable-pip-version-check --progress-bar off -e '.[test]'
	@echo "==> installed: $$($(BIN)/python -c 'import tdeadrc; print("tdeadrc", tdeadrc.__version__)')"
	@echo "==> compiling the shipped scenarios' closed loops into the cache (one line each)"
	$(BIN)/python -m tdeadrc.paper.warmup
	touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/tdeadrc reproduce --out $(OUT)

# the whole suite, fast tests and the slow end-to-end checks together, on every CPU
test: $(STAMP)
	$(PYTEST)

test-fast: $(STAMP)
	$(PYTEST) -m "not slow"

test-slow: $(STAMP)
	$(PYTEST) -m slow

# line coverage of the package over the whole suite (report on the terminal and in htmlcov/);
# with the figure cache off, so that the figures' drawing code runs whatever an earlier run
# left in the cache and the figure is the same from one run to the next
coverage: $(STAMP)
	TDEADRC_FIGURE_CACHE=0 $(PYTEST) --cov=tdeadrc --cov-report=term --cov-report=html

# sdist and wheel built, installed into a clean environment and smoke-tested
dist-check: $(STAMP)
	tests/dist_smoke.sh $(BIN)/python

DOCS_STAMP := $(VENV)/.docs-stamp

$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test,docs]'
	touch $(DOCS_STAMP)

# the site (docs/_build/html), warnings as errors; the gallery examples and the paper's
# experiments run while it builds; then the doctest of the pages' code blocks
docs: $(DOCS_STAMP)
	$(BIN)/python -m sphinx -W --keep-going -q -b html docs docs/_build/html
	$(BIN)/python -m sphinx -W --keep-going -q -b doctest -D plot_gallery=0 \
	    -D tdeadrc_reproduce_run=0 docs docs/_build/doctest

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_loop.py
	$(BIN)/python benchmarks/bench_reproduce.py

clean:
	rm -rf $(VENV) $(OUT) build dist htmlcov .coverage src/*.egg-info
