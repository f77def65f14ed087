#!/usr/bin/env bash
# The honest study (issue 23): does optimism help imitation when the critics learn only from the
# learned reward? Every part is planned by studies/honest-study.yaml; re-running skips what is
# done and resumes what is not (the committed checkpoint.pt of an unfinished run included).
set -euo pipefail
soar run --study studies/honest-study.yaml --workers 2
soar report docs/honest-study/runs --reference paper --out docs/honest-study/report
python docs/honest-study/summarise.py > docs/honest-study/per_seed.md
# the required comparison and its remedy arm alone (parts a and b-best; the folder holds every part)
soar report --study studies/honest-study.yaml --part a,b-best --reference paper --out docs/honest-study/report-a-b-best
