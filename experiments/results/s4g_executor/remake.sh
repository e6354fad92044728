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
$G s4g evaluate $R/net/model.pt --labels $R/novel_test
$G s4g evaluate $R/net/model.pt --labels $R/novel1_test
# one grasp per scene, 200 paired scenes; the policy's options measured paired against its default
P=s4g:$R/net/model.pt
$G grasp --policy $P --policy "$P?min_width_mm=38" --policy "$P?surface_mm=15" --policy "$P?beta=0" \
    --policy "$P?beta=50" --scene random_test1 --scene random_test5 --trials 200 --seed 5000 --workers 2 --quiet \
    --out experiments/results/s4g_executor/robot
# the labeller's verdict on the net's own executed grasps
$G s4g calibrate --policy $P --scene random_test5 --seed 5000 --scenes 50 --per-scene 4 \
    --out experiments/results/s4g_executor/calibration_net_random_test5 --quiet
# the labeller's ceiling on the same scenes (privileged)
$G grasp --policy s4g-oracle --scene random_test1 --scene random_test5 --trials 200 --seed 5000 --workers 2 --quiet \
    --out experiments/results/s4g_executor/oracle
