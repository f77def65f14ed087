#!/usr/bin/env bash
# Commit the honest study's runs as they stand: every started run's files, the checkpoint of each
# unfinished one (force-added: checkpoint.pt is gitignored) so the next session resumes it
# exactly, the removal of checkpoints of runs that finished, and per_seed.md rewritten from
# the curves. Safe while the study runs (each file is replaced atomically by its writer).
set -euo pipefail
cd "$(dirname "$0")/../.."
R=docs/honest-study/runs
files=()
for d in "$R"/Hopper-v5__*/; do
  [ -f "$d/curve.parquet" ] || continue  # planned, not started: nothing to keep yet
  for f in config.json curve.parquet log.txt provenance.json status.json agent.pt; do
    [ -f "$d$f" ] && files+=("$d$f")
  done
  if [ -f "${d}checkpoint.pt" ]; then git add -f "${d}checkpoint.pt"; fi
done
git ls-files "$R" | grep 'checkpoint.pt$' | while read -r f; do [ -f "$f" ] || git rm -q --cached "$f"; done
git add "${files[@]}"
summary=$(.venv/bin/python docs/honest-study/summarise.py)
printf '%s\n' "$summary" > docs/honest-study/per_seed.md
git add docs/honest-study/per_seed.md
git commit -q -m "honest study: the runs so far ($(echo "$summary" | head -1 | tr -d '*' | cut -d. -f1); checkpoints of unfinished runs carried)" -- "$R" docs/honest-study/per_seed.md
git log --oneline | head -1
