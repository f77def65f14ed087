#!/usr/bin/env bash
# Start (or resume) the honest study in the background: every planned run of
# studies/honest-study.yaml, two at a time, niced, from a frozen checkout of the committed code
# (a detached git worktree at HEAD: edits to the working tree never reach a run that starts
# later, and each run's provenance.json still names the commit it ran). Finished runs are
# skipped and unfinished ones resume from their committed checkpoints. Progress: tail -f $LOG.
#   docs/honest-study/continue.sh [--part a,...]   (then docs/honest-study/stop.sh and commit.sh)
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
code="${SOAR_STUDY_CODE:-/tmp/soar-honest-study-code}"
LOG="${SOAR_STUDY_LOG:-/tmp/soar-honest-study.log}"
git -C "$repo" worktree remove --force "$code" 2>/dev/null || rm -rf "$code"
git -C "$repo" worktree prune
git -C "$repo" worktree add -q --detach "$code" HEAD
cd "$code"
PYTHONPATH="$code" OMP_NUM_THREADS=1 nohup setsid nice -n 10 "$repo/.venv/bin/python" -m soar_cli.app \
  run --study "$repo/studies/honest-study.yaml" --out "$repo/docs/honest-study/runs" \
  --expert-dir "$repo/expert_data" --workers 2 "$@" > "$LOG" 2>&1 &
echo "honest study started from $(git -C "$repo" rev-parse --short HEAD) (pid $!); log $LOG"
