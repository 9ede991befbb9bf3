# Two entry points (see README): `make demo` runs the main job on its built-in default,
# `make test` runs the test suite. Both create or refresh .venv and install the package into it.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
# Threaded BLAS on 16x16 matrices is ~100x slower on this 2-core machine: pin everything to 1.
export OMP_NUM_THREADS := 1
export OPENBLAS_NUM_THREADS := 1
export MKL_NUM_THREADS := 1

.PHONY: demo docs lint test venv
# The install step also fetches DAQP's C sources (its PyPI sdist, through pip) for the C and target
# paths: a benchmark never downloads anything.
venv: $(STAMP)
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test,casadi,docs]'
	$(VENV)/bin/qpbench-husky target fetch || echo "make: DAQP's C sources not fetched; its C and target paths are unavailable"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/qpbench-husky demo

# The guide as a site (mkdocs.yml) in build/site/, warnings as errors; tests/test_docs.py runs the same build.
docs: $(STAMP)
	$(VENV)/bin/mkdocs build --strict

lint: $(STAMP)
	$(VENV)/bin/ruff check qpbench_husky tests scripts
	$(VENV)/bin/mypy

# `make test` runs the whole suite: pytest's exit code passes through, so a suite that collects
# nothing (exit 5) fails. `make test TESTS="tests/test_pick.py -k rule"` runs a selection; only
# such a deliberate selection may select nothing and still succeed.
TESTS ?=
test: lint
	$(VENV)/bin/python -m pytest -q $(TESTS); rc=$$?; \
	if [ $$rc -eq 5 ] && [ -n "$(strip $(TESTS))" ]; then echo "no tests selected by TESTS=$(TESTS)"; exit 0; fi; \
	exit $$rc
