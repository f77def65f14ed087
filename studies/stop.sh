#!/usr/bin/env bash
# Stop a study started by studies/continue.sh at a safe point, before studies/commit.sh. The
# `soar run` supervisors are killed first (SIGKILL): a supervisor whose runs are interrupted goes
# on to the study file's next part, so a SIGTERM to the runs alone starts new ones. Each training
# process then sees that the `soar run` that started it is gone, checkpoints at its next step and
# exits (status pending); this waits for that (at most 5 minutes).
#   studies/stop.sh STUDY
set -euo pipefail
study="${1:?usage: studies/stop.sh STUDY}"
repo="$(cd "$(dirname "$0")/.." && pwd)"
runs="$repo/$(sed -n 's/^out: *//p' "$repo/studies/$study.yaml")"
pkill -KILL -f "soar_cli.app run --study .*/$study.yaml" || true
for _ in $(seq 300); do
  pgrep -f "submitit.* $runs/_submitit" >/dev/null || { echo "$study stopped"; exit 0; }
  sleep 1
done
echo "training processes still running after 5 minutes: pgrep -af submitit" >&2
exit 1
