# The README's two commands: `make demo` and `make test`. Everything is installed here, not by hand.
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
EXTRAS ?= all,dev,docs
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Every package version the project is tested with (torch aside: TORCH_SPEC picks it), written by
# uv from pyproject.toml and requirements/tools.in. `make lock` adds what new requirements need and
# keeps the other pins; `make upgrade` moves every pin to the newest release and runs the tests.
LOCK := requirements/constraints.txt
# uv reads no pip configuration: hand it the local wheel folders pip uses on this machine (the CPU
# torch wheel lies there), so the lock describes the torch build that gets installed
FIND_LINKS := $(foreach d,$(sort $(subst :, ,$(PIP_FIND_LINKS)) $(shell $(PYTHON) -m pip config get global.find-links 2>/dev/null)),--find-links $(d))

.PHONY: demo test docs lint format bench bench-peer clean lock upgrade

$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -c $(LOCK) pip setuptools
	# torch first: this spec takes the CPU build on disk; a bare `torch` would pull CUDA wheels
	$(BIN)/pip install -q -c $(LOCK) "$(TORCH_SPEC)"
	$(BIN)/pip install -q -c $(LOCK) --no-build-isolation -e ".[$(EXTRAS)]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/torchfem demo --out out

# one pytest-xdist worker per core (tests/conftest.py gives each one thread); the slow tests
# (hypothesis fuzzing, whole design runs) are taken first by whichever worker is free
PYTEST_ARGS ?= -n auto --dist worksteal
test: $(STAMP)
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

# the site, strict; its gallery runs docs/examples/plot_*.py at full size (the published site);
# TORCHFEM_EXAMPLE_SMALL=1 make docs runs them at the tests' reduced size (CI: .ci/run)
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# Re-resolve the lock from pyproject.toml; UPGRADE=--upgrade moves every pin to the newest release
lock: $(STAMP)
	printf '%s\n' "$(TORCH_SPEC)" > $(VENV)/torch-spec.txt
	$(BIN)/uv pip compile pyproject.toml requirements/tools.in --all-extras $(UPGRADE) \
		--python $(BIN)/python -c $(VENV)/torch-spec.txt --no-emit-package torch \
		$(FIND_LINKS) --custom-compile-command "make lock" --quiet -o $(LOCK)

# One deliberate step to new releases: newest pins, the venv moved to them, the whole suite
upgrade:
	$(MAKE) lock UPGRADE=--upgrade
	$(BIN)/pip install -q -c $(LOCK) pip setuptools
	$(BIN)/pip install -q -c $(LOCK) "$(TORCH_SPEC)"
	$(BIN)/pip install -q -c $(LOCK) --no-build-isolation -e ".[$(EXTRAS)]"
	touch $(STAMP)
	$(MAKE) test

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_core.py --compare $(BENCH_ARGS)

# PyPI's torch-fem also imports as `torchfem`: it lives in its own venv under .bench/
bench-peer: $(STAMP)
	test -x .bench/venv/bin/python || ($(PYTHON) -m venv .bench/venv && \
		.bench/venv/bin/pip install -q "$(TORCH_SPEC)" && .bench/venv/bin/pip install -q torch-fem)
	.bench/venv/bin/python benchmarks/bench_vs_torchfem_peer.py $(BENCH_ARGS)

clean:
	rm -rf $(VENV) out site
