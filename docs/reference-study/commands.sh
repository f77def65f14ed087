#!/usr/bin/env bash
# The reference study (issue 13): Hopper-v5, ML-IRL and ML-IRL+SOAR, critics on the env reward
# (the paper's public code) and on the learned reward (soar's default), 3 seeds, 100k steps,
# with the shipped expert; then the report with the paper's curves beside ours.
set -euo pipefail
OUT=${OUT:-results/reference-study}
for s in 0, 1, 2,; do  # seed by seed, so that every configuration has a seed early
  soar run --algos ml-irl,ml-irl+soar --envs Hopper-v5 --seeds "$s" --steps 100000 \
    --critic-reward env,learned --out "$OUT" --backend local --workers 1
done
# the reward-step ablation for the learned-reward runs (2 seeds, 50k steps); the shipped
# ablation-runs/ were made by docs/reference-study/ablation.py at commit 11d3299
soar run --study studies/reward-step-ablation.yaml
soar report "$OUT" --reference paper --out docs/reference-study/report
