# Two commands set everything up on a fresh machine: `make demo` and `make test`.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# when make started: the demo's closing line counts the set-up too
T0 := $(shell date +%s)

.PHONY: demo test bench lint clean

# The installer is uv (a PyPI package, put into the venv by its pip): it installs in seconds what
# pip takes minutes over, mostly by not compiling all of torch to bytecode up front. uv reads no
# pip configuration, so it is handed pip's own (`pip config list`: find-links, indexes and
# constraints, from files or PIP_* variables; file:// indexes that do not exist are left out) and
# pip's choice among indexes (the best version on any of them: unsafe-best-match). Where uv cannot
# be installed, pip does it all, as before.
PIP_CONFIG_FLAGS = $(BIN)/pip config list 2>/dev/null \
	| sed -n "s/^[^.]*\.\(find-links\|index-url\|extra-index-url\|constraint\)='\(.*\)'$$/\1 \2/p" \
	| while read -r key values; do for v in $$values; do \
	    case $$v in file://*) test -e "$${v\#file://}" || continue;; esac; \
	    printf -- '--%s %s ' "$$key" "$$v"; done; done

# uv compiles no bytecode (pip compiles all of torch, a minute of CPU), and where
# PYTHONDONTWRITEBYTECODE is set no process writes any, so each run would compile torch again
# (5-10 s of CPU each): compile, once, what soar's commands import.
WARM = PYTHONDONTWRITEBYTECODE= $(BIN)/python -c "import torch, torch._dynamo, \
	gymnasium.envs.classic_control, pandas, pyarrow.parquet, matplotlib.pyplot, submitit, \
	soar_cli.app, soar_core.train.loop, soar_core.train.packed, soar_core.report.build, soar_core.report.figures"

# CPU-only machines get the CPU wheel of torch first (a plain `torch` pulls a multi-GB CUDA
# build); machines with an NVIDIA driver let the installer choose a CUDA build within the
# package's range.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	if $(BIN)/pip install -q uv; then \
	  install="$(BIN)/uv pip install -q --python $(BIN)/python --index-strategy unsafe-best-match \
	    --link-mode copy $$($(PIP_CONFIG_FLAGS))"; \
	else $(BIN)/pip install -q --upgrade pip; install="$(BIN)/pip install -q"; fi; \
	if command -v nvidia-smi >/dev/null 2>&1; then $$install "torch>=2.2,<3"; \
	else $$install torch==2.13.0; fi && \
	$$install -e ".[test]"
	$(WARM)
	touch $(STAMP)

demo: $(STAMP)
	OMP_NUM_THREADS=1 SOAR_DEMO_T0=$(T0) $(BIN)/python -m soar_cli.demo

# -rs prints why a test was skipped: the SLURM tests start a real one-node cluster
# (tests/slurm/, needs root and apt-get) and say so when they cannot.
test: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -rs tests

bench: $(STAMP)
	$(BIN)/python bench/critic_update.py

# ruff, and the import contracts of pyproject.toml's [tool.importlinter] (import-linter)
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports

clean:
	rm -rf $(VENV) results report
