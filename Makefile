# Developer entry points. `make test` / `make demo` create .venv on first use.
PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# torch is pinned to the release whose CPU wheel lies on disk here; installing it before the
# project keeps pip from resolving plain `torch` (a multi-GB CUDA build).
TORCH_PIN ?= torch==2.13.0
EXTRAS ?= test,render,extra,zoo
PYTEST_ARGS ?=

.PHONY: install test demo train-demo lint bench clean distclean

install: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --upgrade pip
	$(VPY) -m pip install $(TORCH_PIN)
	$(VPY) -m pip install -e '.[$(EXTRAS)]'
	@touch $@

# two workers, one core each: torch, MKL and numba's parallel kernels keep to one thread per worker
test: $(STAMP)
	@if $(VPY) -c "import xdist" 2>/dev/null; then \
		set -x; OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1 $(VPY) -m pytest -n 2 $(PYTEST_ARGS) tests; \
	else \
		set -x; $(VPY) -m pytest $(PYTEST_ARGS) tests; \
	fi

# the shipped SACHA model plans for den312d beside PIBT and greedy (no training; under 3 minutes)
demo: $(STAMP)
	$(VPY) -m sb3_sacha.cli.demo

# a few minutes' training from scratch on small maps, with a learning curve
train-demo: $(STAMP)
	$(VPY) -m sb3_sacha.cli.demo --train

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy sb3_sacha

bench: $(STAMP)
	$(VPY) benchmarks/env_speed.py

clean:
	rm -rf build dist *.egg-info .pytest_cache .ruff_cache .mypy_cache .hypothesis
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -exec rm -rf {} +

# Also removes the virtual environment (the next `make test` recreates it).
distclean: clean
	rm -rf $(VENV)
