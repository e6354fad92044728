#!/usr/bin/env bash
# The S4G learner on the executor-model labels: label sets, the net, its held-out and robot figures.
set -euo pipefail
G=${SELFSUP_GRASP:-selfsup-grasp}
R=runs/s4g_exec
$G s4g labels experiments/s4g/labels_mix_small.toml --out $R/mix --quiet
$G s4g labels experiments/s4g/labels_novel.toml --out $R/novel --quiet
$G s4g labels experiments/s4g/labels_novel_test.toml --out $R/novel_test --quiet
$G s4g labels experiments/s4g/labels_novel1_test.toml --out $R/novel1_test --quiet
$G s4g train --labels $R/mix --val $R/novel --out $R/net --quiet
for t in novel_test novel1_test; do
    $G s4g evaluate $R/net/model.pt --labels $R/$t --out experiments/results/s4g_executor/net/heldout_$t
done
# one grasp per scene, 200 paired scenes; the policy's options measured paired against the grasp as
# predicted (the committed table was made when that was the default: its first row is "$P" there,
# and its "?min_width_mm=38" row is today's default)
P=s4g:$R/net/model.pt
$G grasp --policy "$P?min_width_mm=0" --policy "$P?min_width_mm=38" --policy "$P?min_width_mm=0&surface_mm=15" \
    --policy "$P?min_width_mm=0&beta=0" --policy "$P?min_width_mm=0&beta=50" --scene random_test1 --scene random_test5 --trials 200 --seed 5000 --workers 2 --quiet \
    --out experiments/results/s4g_executor/robot
# the labeller's verdict on the net's own executed grasps
$G s4g calibrate --policy $P --scene random_test5 --seed 5000 --scenes 50 --per-scene 4 \
    --out experiments/results/s4g_executor/calibration_net_random_test5 --quiet
# pile and packed under GIGA's protocol
$G compare experiments/compare/giga_small_s4g_executor_remade.toml --out runs/giga_s4g_executor_small --workers 2
$G compare experiments/compare/giga_small_labeller_executor_remade.toml --out runs/giga_executor_small --workers 2
# the labeller against physics on uniformly sampled frames
$G s4g calibrate --scene random_test5 --seed 5000 --scenes 40 --per-scene 20 \
    --out experiments/results/s4g_executor/calibration_random_test5 --quiet
$G s4g calibrate --scene random_test1 --seed 5000 --scenes 80 --per-scene 10 \
    --out experiments/results/s4g_executor/calibration_random_test1 --quiet
# the labeller's ceiling on the same scenes (privileged)
$G grasp --policy s4g-oracle --scene random_test1 --scene random_test5 --trials 200 --seed 5000 --workers 2 --quiet \
    --out experiments/results/s4g_executor/oracle
