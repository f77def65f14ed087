#!/usr/bin/env bash
# Start (or resume) a study in the background: every planned run of studies/STUDY.yaml (or the
# parts named), two at a time, niced, from a frozen checkout of the committed code (a detached
# git worktree at HEAD: edits to the working tree never reach a run that starts later, and each
# run's provenance.json still names the commit it ran). Finished runs are skipped and unfinished
# ones resume from their committed checkpoints. Progress: tail -f $LOG.
#   studies/continue.sh STUDY [--part a,...]   (then studies/stop.sh STUDY and studies/commit.sh STUDY)
# Two at once (distinct parts): give the second its own SOAR_STUDY_CODE and SOAR_STUDY_LOG.
set -euo pipefail
study="${1:?usage: studies/continue.sh STUDY [soar run options], STUDY as in studies/STUDY.yaml}"
shift
repo="$(cd "$(dirname "$0")/.." && pwd)"
file="$repo/studies/$study.yaml"
[ -f "$file" ] || { echo "no study file $file" >&2; exit 2; }
out="$(sed -n 's/^out: *//p' "$file")"  # relative to the repository, like the study file's
code="${SOAR_STUDY_CODE:-/tmp/soar-$study-code}"
LOG="${SOAR_STUDY_LOG:-/tmp/soar-$study.log}"
git -C "$repo" worktree remove --force "$code" 2>/dev/null || rm -rf "$code"
git -C "$repo" worktree prune
git -C "$repo" worktree add -q --detach "$code" HEAD
cd "$code"
PYTHONPATH="$code" OMP_NUM_THREADS=1 nohup setsid nice -n 10 "$repo/.venv/bin/python" -m soar_cli.app \
  run --study "$file" --out "$repo/$out" --expert-dir "$repo/expert_data" --workers 2 "$@" \
  > "$LOG" 2>&1 &
echo "$study started from $(git -C "$repo" rev-parse --short HEAD) (pid $!); log $LOG"
