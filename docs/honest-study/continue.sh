#!/usr/bin/env bash
# Start (or resume) the honest study in the background: every planned run of
# studies/honest-study.yaml, two at a time, niced, from a frozen copy of the committed code (so
# edits to the working tree never reach a run that starts later). Finished runs are skipped and
# unfinished ones resume from their committed checkpoints. Progress: tail -f $LOG.
#   docs/honest-study/continue.sh [--part a,...]        (then docs/honest-study/commit.sh)
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
code="${SOAR_STUDY_CODE:-/tmp/soar-honest-study-code}"
LOG="${SOAR_STUDY_LOG:-/tmp/soar-honest-study.log}"
rm -rf "$code" && mkdir -p "$code"
git -C "$repo" archive HEAD | tar -x -C "$code"
cd "$code"
PYTHONPATH="$code" OMP_NUM_THREADS=1 nohup setsid nice -n 10 "$repo/.venv/bin/python" -m soar_cli.app \
  run --study "$repo/studies/honest-study.yaml" --out "$repo/docs/honest-study/runs" \
  --expert-dir "$repo/expert_data" --workers 2 "$@" > "$LOG" 2>&1 &
echo "honest study started from $(git -C "$repo" rev-parse --short HEAD) (pid $!); log $LOG"
