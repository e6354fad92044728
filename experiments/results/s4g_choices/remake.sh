#!/usr/bin/env bash
# The S4G net taught the nearest of each point's 8 choices (issue 34): label sets, two nets
# (400 and 1000 scenes at the same number of steps), their held-out and robot figures, pile/packed.
# The committed net of ../s4g_executor (runs/s4g_exec/net, one target per point) is the paired baseline.
set -euo pipefail
G=${SELFSUP_GRASP:-selfsup-grasp}
R=runs/s4g_k8
O=experiments/results/s4g_choices
$G s4g labels experiments/s4g/labels_novel.toml --out $R/novel --quiet
$G s4g labels experiments/s4g/labels_mix_small.toml --scenes 1000 --out $R/mix --quiet
$G s4g labels experiments/s4g/labels_novel_test.toml --out $R/novel_test --quiet
$G s4g labels experiments/s4g/labels_novel1_test.toml --out $R/novel1_test --quiet
# the same 16,000 steps: 400 scenes x 80 epochs (halved every 25), 1000 x 32 (every 10); side by side, a core each
$G s4g train --labels $R/mix --scenes 400 --val $R/novel --out $R/net400 --threads 1 --quiet &
$G s4g train --labels $R/mix --epochs 32 --step-epochs 10 --val $R/novel --out $R/net1000 --threads 1 --quiet
wait
for n in net400 net1000; do
    for t in novel_test novel1_test; do
        $G s4g evaluate $R/$n/model.pt --labels $R/$t --out $O/$n/heldout_$t
    done
    cp $R/$n/log.csv $O/$n/training_log.csv; cp $R/$n/curve.png $O/$n/training_curve.png
done
# robot: one grasp per scene, 200 paired scenes on seeds no S4G choice was made on
$G grasp --policy s4g:runs/s4g_exec/net/model.pt --policy s4g:$R/net400/model.pt --policy s4g:$R/net1000/model.pt \
    --scene random_test1 --scene random_test5 --trials 200 --seed 7000 --workers 2 --quiet --out $O/robot
$G s4g consistency experiments/s4g/labels_mix_small.toml --scenes 20 --workers 2 --quiet > $O/consistency.txt
