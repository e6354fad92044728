#!/bin/bash
# The family data point of issue 38: 10K + 10K random planar trials on GIGA's training families,
# the small preset's 18-head CNN on both, GIGA's protocol on the novel-object test rounds.
# families_curve/run.sh and families_100k/run.sh grow the same stores (to 20000, then 50000
# trials each) and train on all of them: run the three in that order.
set -euo pipefail
S=${SELFSUP:-selfsup-grasp}
OUT=${1:-runs/families_20k}
$S collect pinto_gupta_stage0_pile --trials 10000 --out $OUT/stage0_pile --workers 2 --quiet
$S collect pinto_gupta_stage0_packed --trials 10000 --out $OUT/stage0_packed --workers 2 --quiet
$S pinto-gupta train --data $OUT/stage0_pile --data $OUT/stage0_packed --out $OUT/cnn0 --quiet
$S compare experiments/results/families_20k/compare.toml --path cnn=$OUT/cnn0/model.pt --out $OUT/compare --workers 2 --quiet
