# gibbs-marl — every target sets itself up: a fresh clone needs only Python 3.11.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-dev
BENCH_STAMP := $(VENV)/.installed-bench

.PHONY: setup test test-portable demo bench lint format clean exercise notebooks figures

setup: $(STAMP)

# Re-installs only when pyproject.toml changes; otherwise `make setup` is a no-op.
$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (set PYTHON=/path/to/python3.11)"; exit 1; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	@touch $@

$(BENCH_STAMP): $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev,bench]'
	@touch $@

test: setup
	$(PY) -m pytest

# The numerical tests again on other CPU code paths (issue 24): MKL's conditional-numerical-
# reproducibility mode, torch's baseline (non-AVX) kernels and Numba's generic x86-64 target, all
# at once. A float tolerance tuned to this machine's vector units fails here, on the developer's
# machine, not first on someone else's; see the docstring of tests/flocking/test_kernels.py.
PORTABLE_ENV := MKL_CBWR=COMPATIBLE ATEN_CPU_CAPABILITY=default NUMBA_CPU_NAME=generic
test-portable: setup
	$(PORTABLE_ENV) $(PY) -m pytest -p no:cacheprovider tests/flocking tests/pgm tests/rl

demo: setup
	@for f in book/chapter*.py; do \
		m=$$(basename $$f .py); echo "=== python -m book.$$m ==="; \
		$(PY) -m book.$$m || exit 1; \
	done
	@echo "=== python -m book.errata --gather runs/checks ==="
	@$(PY) -m book.errata --gather runs/checks

bench: $(BENCH_STAMP)
	@for f in tests/bench/bench_*.py; do \
		echo "=== $$f ==="; $(PY) $$f || exit 1; \
	done

# One exercise's check (book/exercises/): `make exercise N=3.1`; `python -m book.exercises list`.
N ?=
exercise: setup
	@test -n "$(N)" || { echo "usage: make exercise N=3.1  (python -m book.exercises list shows them)"; exit 1; }
	@$(PY) -m book.exercises check $(N)

# The design search of issue 21 on validation episodes (flocking/tune.py; `tune` extra):
# `make tune ARGS="--trials 16 --budget 4e6"`; on a cluster, ARGS="--address ray://host:10001".
TUNE_STAMP := $(VENV)/.installed-tune
ARGS ?=

$(TUNE_STAMP): $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev,tune]'
	@touch $@

.PHONY: tune
tune: $(TUNE_STAMP)
	$(PY) -m flocking.tune $(ARGS)

# The `# %%` scripts as .ipynb copies under runs/notebooks/ (book/notebooks.py; `notebooks` extra).
NOTEBOOKS_STAMP := $(VENV)/.installed-notebooks

$(NOTEBOOKS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev,notebooks]'
	@touch $@

notebooks: $(NOTEBOOKS_STAMP)
	$(PY) -m book.notebooks

# Every figure the report has a counterpart for, as PNG under runs/figures/: the recordings are
# written and screenshotted in the real Rerun viewer, headless (book/figures.py). It needs a Vulkan
# driver; on a CPU, Mesa's: apt-get install -y mesa-vulkan-drivers (the script says so if missing).
figures: setup
	$(PY) -m book.figures

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: setup
	$(PY) -m ruff check --fix .
	$(PY) -m ruff format .

clean:
	rm -rf $(VENV) runs/*.rrd .pytest_cache .ruff_cache .hypothesis

# Mutation testing of the math modules (issue 15; not part of `test` or CI): tests/mutate.py,
# mutmut 3 in per-module snapshots under runs/mutate/, report in runs/mutate/report*.md.
# One module: `make mutate MODULE=pgm/graph.py`; mutants at once: JOBS=2.
MUTATE_STAMP := $(VENV)/.installed-mutate
MODULE ?=
JOBS   ?= 2

$(MUTATE_STAMP): $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev,mutate]'
	@touch $@

.PHONY: mutate
mutate: $(MUTATE_STAMP)
	$(PY) tests/mutate.py --jobs $(JOBS) $(MODULE)
