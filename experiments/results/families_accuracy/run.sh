#!/bin/bash
# The families' data-size curve in test accuracy (issue 38): a balanced novel-object test set on
# each family (pile_test, packed_test: 1000 points, 300 of them replayed at all 18 angles), and every
# net of the GSR / DR curve (families_curve/curve.md) made again the way it was made - the two random
# family campaigns grown in place to 5000, 10000, 20000 and 50000 trials each (the stores of
# families_20k/, families_curve/ and families_100k/, from nothing), the same train command on all of
# them at each point - then scored on both test sets. Each net's training log is set against the
# committed one (repeat.md): on another processor torch's kernels give other weights, so every net
# also runs GIGA's protocol again (compare.toml), with random planar as the simulation's fingerprint.
# New here: the 18 heads on RGB-D at 100K. 91 min on 2 cores (AMD EPYC, 2026-12-23).
# Resumable: a campaign resumes by itself, a net cut short resumes from its checkpoint.
set -euo pipefail
S=${SELFSUP:-selfsup-grasp}
F=${FAMILIES:-runs/families_20k}
OUT=${1:-runs/families_accuracy}
HERE=experiments/results/families_accuracy
for family in pile packed; do
  $S pinto-gupta testset experiments/novel_test_$family.toml --out $OUT/test_$family --size 1000 --oracle-points 300 \
      --workers 2 --quiet
done
net() {  # net NAME [train options]: the train command of the curve's points, on all of both stores
  local name=$1; shift
  # trained to its end: kept (train refuses a run folder once its stores have grown); cut short: resumed
  [ -f $OUT/nets/$name/trained ] || { $S pinto-gupta train --data $F/stage0_pile --data $F/stage0_packed \
      --out $OUT/nets/$name --quiet "$@" && touch $OUT/nets/$name/trained; }
}
grow() {  # grow N: both family campaigns to N random trials each
  for family in pile packed; do
    $S collect pinto_gupta_stage0_$family --trials $1 --out $F/stage0_$family --workers 2 --quiet
    cp $F/stage0_$family/summary.md $OUT/summary_${family}_$1.md
  done
}
grow 5000;  net cnn10k
grow 10000; net cnn20k
grow 20000; net cnn40k; net shared40k --heads shared
grow 50000; net cnn100k; net shared100k --heads shared; net shared100k_rgbd --heads shared --input rgbd
net cnn100k_rgbd --input rgbd
$S compare $HERE/compare.toml --path nets=$OUT/nets --out $OUT/compare --workers 2 --quiet
cp $OUT/compare/{giga,comparison,taxonomy}.{md,csv} $HERE/
cp $OUT/nets/cnn100k_rgbd/log.csv $HERE/cnn100k_rgbd_log.csv; cp $OUT/nets/cnn100k_rgbd/curve.png $HERE/cnn100k_rgbd_curve.png
python $HERE/accuracy.py $OUT
# the best method's spread over training seeds (seed 0 is shared100k_rgbd; its episodes reused)
for seed in 1 2; do net shared100k_rgbd_seed$seed --heads shared --input rgbd --seed $seed; done
mkdir -p $OUT/compare_seeds && cp -rn $OUT/compare/cells $OUT/compare_seeds/
$S compare $HERE/compare.toml --variant seeds --path nets=$OUT/nets --out $OUT/compare_seeds --workers 2 --quiet
for f in md csv; do cp $OUT/compare_seeds/comparison.$f $HERE/comparison_seeds.$f; cp $OUT/compare_seeds/giga.$f $HERE/giga_seeds.$f; done
