#!/bin/bash
# The families' data-size curve at 100K (issue 38): the two family campaigns of families_20k
# resumed from 20000 to 50000 random trials each (in place, as families_curve/run.sh grew them from
# 10000 to 20000: run the two earlier scripts first, this one after them); the small preset's
# 18-head CNN and the shared head on all 100000 (15 epochs, the train command's default, as every
# point of the curve); then GIGA's protocol on the novel-object rounds of every committed GIGA
# table, paired on the same rounds with the 40K nets (their episode cells reused from
# families_curve's run).
set -euo pipefail
S=${SELFSUP:-selfsup-grasp}
F=${FAMILIES:-runs/families_20k}
CURVE=${CURVE:-runs/stages_families}
OUT=${1:-runs/families_100k}
HERE=experiments/results/families_100k
$S collect pinto_gupta_stage0_pile --trials 50000 --out $F/stage0_pile --workers 2 --quiet
$S collect pinto_gupta_stage0_packed --trials 50000 --out $F/stage0_packed --workers 2 --quiet
# the shared head first (the best method), paired with its 40K self; then the 18 heads; the shared
# head on RGB-D; one stage of prior-sampled trials on the 100K 18-head net (its stage 0 given). Every
# net on the same cells (the 40K nets' episodes reused from families_curve's run).
mkdir -p $OUT/compare_shared && cp -rn $CURVE/compare/cells $OUT/compare_shared/
$S pinto-gupta train --data $F/stage0_pile --data $F/stage0_packed --heads shared --out $OUT/shared100k --quiet
$S compare $HERE/compare.toml --variant shared --path curve=$CURVE --path big=$OUT --out $OUT/compare_shared --workers 2 --quiet
$S pinto-gupta train --data $F/stage0_pile --data $F/stage0_packed --out $OUT/cnn100k --quiet
$S pinto-gupta train --data $F/stage0_pile --data $F/stage0_packed --heads shared --input rgbd --out $OUT/shared100k_rgbd --quiet
mkdir -p $OUT/compare_rgbd && cp -rn $OUT/compare_shared/cells $OUT/compare_rgbd/
$S compare $HERE/compare.toml --variant rgbd --path big=$OUT --out $OUT/compare_rgbd --workers 2 --quiet
$S pinto-gupta stage experiments/stages_families_100k.toml --stage0 $F/stage0_pile --stage0 $F/stage0_packed \
    --stage0-model $OUT/cnn100k/model.pt --out $OUT/stages --workers 2 --quiet
mkdir -p $OUT/compare_stages && cp -rn $OUT/compare_rgbd/cells $OUT/compare_stages/
$S compare $HERE/compare.toml --variant stages --path big=$OUT --out $OUT/compare_stages --workers 2 --quiet
mkdir -p $OUT/compare && cp -rn $OUT/compare_stages/cells $OUT/compare/   # every episode is there: nothing runs again
$S compare $HERE/compare.toml --path curve=$CURVE --path big=$OUT --out $OUT/compare --workers 2 --quiet
cp $OUT/compare/{giga,comparison,taxonomy}.{md,csv} $HERE/
for v in shared rgbd stages; do for f in md csv; do cp $OUT/compare_$v/comparison.$f $HERE/comparison_$v.$f; done; done
cp $OUT/stages/stages.{md,csv} $HERE/
for net in cnn100k shared100k shared100k_rgbd; do cp $OUT/$net/log.csv $HERE/${net}_log.csv; cp $OUT/$net/curve.png $HERE/${net}_curve.png; done
cp $OUT/stages/stage1/model/log.csv $HERE/stage1_log.csv; cp $OUT/stages/stage1/model/curve.png $HERE/stage1_curve.png
for family in pile packed; do cp $F/stage0_$family/summary.md $HERE/stage0_${family}_summary.md; done
python experiments/results/families_curve/curve.py
