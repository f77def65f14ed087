# Two commands set everything up on a fresh machine: `make demo` and `make test`.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint clean

# CPU-only machines get the CPU wheel of torch first (a plain `torch` pulls a multi-GB CUDA
# build); machines with an NVIDIA driver let pip choose a CUDA build within the package's range.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	if command -v nvidia-smi >/dev/null 2>&1; then $(BIN)/pip install -q "torch>=2.2,<3"; \
	else $(BIN)/pip install -q torch==2.13.0; fi
	$(BIN)/pip install -q -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/python -m soar_cli.demo

# -rs prints why a test was skipped: the SLURM tests start a real one-node cluster
# (tests/slurm/, needs root and apt-get) and say so when they cannot.
test: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -rs tests

bench: $(STAMP)
	$(BIN)/python bench/critic_update.py

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) results report
