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
$G grasp --policy s4g:$R/net/model.pt --policy s4g-oracle --scene random_test1 --scene random_test5 --trials 200 --seed 5000 \
    --workers 2 --quiet --out experiments/results/s4g_executor/robot
