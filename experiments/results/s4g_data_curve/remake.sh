#!/usr/bin/env bash
# S4G's data at a fixed compute (issue 47, item 3): every command of README.md, in order.
# Needs the label sets and the 400- and 1000-scene nets of ../s4g_anchored/remake.sh (runs/s4g/).
# About 2 h on 2 cores (AMD EPYC); the trainings run two at a time with one thread each.
set -euo pipefail
G=${SELFSUP_GRASP:-selfsup-grasp}
R=${RUNS:-runs/s4g}
O=experiments/results/s4g_data_curve
# the training mix's same scenes, extended: 2000 and 4000 scenes (the first 1000 are mix1000's)
cp -r $R/mix1000 $R/mix2000 && $G s4g labels experiments/s4g/labels_mix_small.toml --out $R/mix2000 --scenes 2000 --quiet
cp -r $R/mix2000 $R/mix4000 && $G s4g labels experiments/s4g/labels_mix_small.toml --out $R/mix4000 --scenes 4000 --quiet
# the anchored head, 16,000 steps at batch 2 each (400 x 80 epochs), the learning rate halved every ~5,000 steps
$G s4g train --labels $R/mix2000 --val $R/novel --out $R/net_anchored_2000 --head anchored --epochs 16 --step-epochs 5 \
    --threads 1 --quiet &
$G s4g train --labels $R/mix4000 --val $R/novel --out $R/net_anchored_4000 --head anchored --epochs 8 --step-epochs 2 \
    --threads 1 --quiet
wait
# bfloat16 against float32 on the 400-scene recipe (stopped at epoch 32 of 80 to free the cores)
$G s4g train --labels $R/mix --val $R/novel --out $R/net_anchored_bf16 --head anchored --precision bfloat16 --threads 1 \
    --quiet
for n in 400:net_anchored 1000:net_anchored_1000 2000:net_anchored_2000 4000:net_anchored_4000; do
    for t in novel_test novel1_test; do
        $G s4g evaluate $R/${n#*:}/model.pt --labels $R/$t --out $O/heldout_${n%%:*}_$t
    done
done
$G grasp --policy s4g:$R/net_anchored/model.pt --policy s4g:$R/net_anchored_1000/model.pt \
    --policy s4g:$R/net_anchored_2000/model.pt --policy s4g:$R/net_anchored_4000/model.pt \
    --scene random_test1 --scene random_test5 --trials 200 --seed 13000 --workers 2 --quiet --out $O/robot_13000
# the training step's speed, this code at each precision (and the code before, paired: see README)
$G bench s4g --scenes 0 --train $R/mix --steps 40
