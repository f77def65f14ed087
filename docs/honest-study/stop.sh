#!/usr/bin/env bash
# Stop the honest study at a safe point, before docs/honest-study/commit.sh. The `soar run`
# supervisors are killed first (SIGKILL): a supervisor whose runs are interrupted goes on to the
# study file's next part, so a SIGTERM to the runs alone starts new ones. Each training process
# then sees that the `soar run` that started it is gone, checkpoints at its next step and exits
# (status pending); this waits for that (at most 5 minutes).
set -euo pipefail
runs="$(cd "$(dirname "$0")" && pwd)/runs"
pkill -KILL -f "soar_cli.app run --study .*honest-study.yaml" || true
for _ in $(seq 300); do
  pgrep -f "submitit.* $runs/_submitit" >/dev/null || { echo "honest study stopped"; exit 0; }
  sleep 1
done
echo "training processes still running after 5 minutes: pgrep -af submitit" >&2
exit 1
