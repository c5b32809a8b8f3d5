# The README's two commands: `make demo` and `make test`. Everything is installed here, not by hand.
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
EXTRAS ?= all,dev,docs
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test docs lint format bench bench-peer clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first: this spec takes the CPU build on disk; a bare `torch` would pull CUDA wheels
	$(BIN)/pip install -q "$(TORCH_SPEC)"
	$(BIN)/pip install -q -e ".[$(EXTRAS)]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/torchfem demo --out out

test: $(STAMP)
	$(BIN)/python -m pytest -q

docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_core.py --compare $(BENCH_ARGS)

# PyPI's torch-fem also imports as `torchfem`: it lives in its own venv under .bench/
bench-peer: $(STAMP)
	test -x .bench/venv/bin/python || ($(PYTHON) -m venv .bench/venv && \
		.bench/venv/bin/pip install -q "$(TORCH_SPEC)" && .bench/venv/bin/pip install -q torch-fem)
	.bench/venv/bin/python benchmarks/bench_vs_torchfem_peer.py $(BENCH_ARGS)

clean:
	rm -rf $(VENV) out site
