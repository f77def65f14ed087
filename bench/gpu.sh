#!/usr/bin/env bash
# On a machine with an NVIDIA GPU (a few minutes): the suite's CUDA-marked tests, then both
# benches on cuda. Run from the repository after `make test` has built .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
SOAR_REQUIRE_CUDA=1 "$PY" -m pytest -q -m cuda tests
"$PY" bench/critic_update.py --device cuda --seconds 5 --precision bf16
"$PY" bench/iteration.py --device cuda
"$PY" bench/packing.py --device cuda --cores 1
