#!/usr/bin/env bash
# Commit a study's runs as they stand: every started run's files, the checkpoint of each
# unfinished one (force-added: checkpoint.pt is gitignored) so the next session resumes it
# exactly, the removal of checkpoints of runs that finished, and, where the study has a
# docs/STUDY/summarise.py, its per_seed.md rewritten from the curves. Safe while the study runs
# (each file is replaced atomically by its writer).
#   studies/commit.sh STUDY
set -euo pipefail
study="${1:?usage: studies/commit.sh STUDY}"
cd "$(dirname "$0")/.."
R="$(sed -n 's/^out: *//p' "studies/$study.yaml")"
files=()
started=0
for d in "$R"/*__s*__*/; do
  [ -f "$d/curve.parquet" ] || continue  # planned, not started: nothing to keep yet
  started=$((started + 1))
  for f in config.json curve.parquet log.txt provenance.json status.json agent.pt; do
    [ -f "$d$f" ] && files+=("$d$f")
  done
  if [ -f "${d}checkpoint.pt" ]; then git add -f "${d}checkpoint.pt"; fi
done
git ls-files "$R" | { grep 'checkpoint.pt$' || true; } | while read -r f; do [ -f "$f" ] || git rm -q --cached "$f"; done
git add "${files[@]}"
paths=("$R")
summary="$started runs started"
if [ -f "docs/$study/summarise.py" ]; then
  summary=$(.venv/bin/python "docs/$study/summarise.py")
  printf '%s\n' "$summary" > "docs/$study/per_seed.md"
  git add "docs/$study/per_seed.md"
  paths+=("docs/$study/per_seed.md")
fi
git commit -q -m "$study: the runs so far ($(echo "$summary" | head -1 | tr -d '*' | cut -d. -f1); checkpoints of unfinished runs carried)" -- "${paths[@]}"
git log --oneline | head -1
