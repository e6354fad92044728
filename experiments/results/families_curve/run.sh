#!/bin/bash
# The families' data-size curve and stages of issue 38: the two family campaigns of families_20k
# resumed to 20000 random trials each; the staged run on them (stage 0: the small preset's
# 18-head CNN on all 40000, the curve's 40K point; stage 1: 3000 + 3000 trials from its prior,
# Gamma = 3); the shared head on the same 40K; then GIGA's protocol on the novel-object rounds for
# the 20K net, the 40K net, stage 1 and the shared head, paired on the same rounds (the 20K
# net's episode cells reused from families_20k).
# Run experiments/results/families_20k/run.sh first: its net is the 20K point; and this one before
# experiments/results/families_100k/run.sh, which grows the same stores to 50000 trials each.
set -euo pipefail
S=${SELFSUP:-selfsup-grasp}
F=${FAMILIES:-runs/families_20k}
OUT=${1:-runs/stages_families}
$S collect pinto_gupta_stage0_pile --trials 20000 --out $F/stage0_pile --workers 2 --quiet
$S collect pinto_gupta_stage0_packed --trials 20000 --out $F/stage0_packed --workers 2 --quiet
$S pinto-gupta stage stages_families_small --stage0 $F/stage0_pile --stage0 $F/stage0_packed --out $OUT --workers 2
$S pinto-gupta train --data $F/stage0_pile --data $F/stage0_packed --heads shared --out $OUT/shared40k --quiet
mkdir -p $OUT/compare && cp -rn $F/compare/cells $OUT/compare/   # the 20K net's episodes, as they were
$S compare experiments/results/families_curve/compare.toml --path cnn20k=$F/cnn0/model.pt --path stages=$OUT \
    --out $OUT/compare --workers 2 --quiet
cp $OUT/compare/{giga,comparison,taxonomy}.{md,csv} $OUT/stages.{md,csv} experiments/results/families_curve/
python experiments/results/families_curve/curve.py
