#!/usr/bin/env bash
# S4G's grasp anchored to the observed surface (issue 47): every command of README.md, in order.
# About 3 h on 2 cores (AMD EPYC); the trainings run two at a time with one thread each.
set -euo pipefail
G=${SELFSUP_GRASP:-selfsup-grasp}
R=${RUNS:-runs/s4g}
O=experiments/results/s4g_anchored
# label sets: training mix (400 and 1000 scenes), validation, held-out tests; the same with anchored targets
for set in mix_small novel novel1 novel_test novel1_test; do
    $G s4g labels experiments/s4g/labels_$set.toml --out $R/$set --quiet
done
cp -r $R/mix_small $R/mix1000 && $G s4g labels experiments/s4g/labels_mix_small.toml --out $R/mix1000 --scenes 1000 --quiet
for set in mix_small novel novel_test novel1_test; do
    $G s4g labels experiments/s4g/labels_${set}_anchored.toml --out $R/${set}_anchored --quiet
done
# how far a grasp centre may miss
$G s4g tolerance $R/novel1 --frames 100 --out $O/tolerance --quiet
# the nets: the two heads on the same labels, the anchored head on anchored targets, on 1000 scenes at the same steps
$G s4g train --labels $R/mix_small --val $R/novel --out $R/net_anchored --head anchored --threads 1 --quiet &
$G s4g train --labels $R/mix_small --val $R/novel --out $R/net_free --head free --threads 1 --quiet
wait
$G s4g train --labels $R/mix_small_anchored --val $R/novel_anchored --out $R/net_anchored_targets --head anchored --threads 1 --quiet &
$G s4g train --labels $R/mix1000 --val $R/novel --out $R/net_anchored_1000 --head anchored --epochs 32 --step-epochs 10 --threads 1 --quiet
wait
for net in net_anchored net_free net_anchored_1000; do
    for t in novel_test novel1_test; do
        $G s4g evaluate $R/$net/model.pt --labels $R/$t --out $O/$net/heldout_$t
    done
done
for t in novel_test novel1_test; do
    $G s4g evaluate $R/net_anchored_targets/model.pt --labels $R/${t}_anchored --out $O/net_anchored_targets/heldout_$t
done
# robot tests on the tuning seeds (5000: the committed scenes): the heads and the decision met on the view
A=$R/net_anchored/model.pt; F=$R/net_free/model.pt
$G grasp --policy s4g:$F --policy s4g:$A --policy "s4g:$A?centre=1" --policy "s4g:$A?deeper_mm=8" \
    --policy "s4g:$A?centre=1&deeper_mm=8" --policy "s4g:$F?centre=1" --scene random_test1 --scene random_test5 \
    --trials 200 --seed 5000 --workers 2 --quiet --out $O/robot_tuning_5000   # deeper_mm was dropped after this run
$G grasp --policy "s4g:$A?centre=1" --policy "s4g:$A?centre=1&check=1" --policy "s4g:$A?check=1" \
    --policy "s4g:$F?centre=1&check=1" --scene random_test1 --scene random_test5 --trials 200 --seed 5000 \
    --workers 2 --quiet --out $O/robot_tuning_5000_check
$G grasp --policy "s4g:$A?centre=1" --policy "s4g:$A?centre=1&table_mm=1" --policy "s4g:$A?centre=1&table_mm=2" \
    --policy "s4g:$A?table_mm=1" --policy "s4g:$F?centre=1&table_mm=1" --scene random_test1 --scene random_test5 \
    --trials 200 --seed 5000 --workers 2 --quiet --out $O/robot_tuning_5000_table
# seeds nobody tuned on: clutter of 5 and 10 (7000), 200 single objects (11000); pile and packed (GIGA's rounds)
$G compare experiments/results/s4g_anchored/compare_heads/compare.toml --path s4g_labels=$R/mix_small --path anchored=$A --path free=$F \
    --out $R/compare_heads --workers 2 --quiet
cp $R/compare_heads/{comparison,taxonomy}.{md,csv} $O/compare_heads/
$G compare experiments/results/s4g_anchored/giga_heads/compare.toml --path free=$F --out $R/giga_heads --workers 2 --quiet
cp $R/giga_heads/{giga,comparison,taxonomy}.{md,csv} $O/giga_heads/
# the anchored head on anchored targets and on 1000 scenes, against the free head, both met on the view (default policy)
$G grasp --policy s4g:$F --policy s4g:$R/net_anchored_targets/model.pt --policy s4g:$R/net_anchored_1000/model.pt \
    --scene random_test1 --scene random_test5 --trials 200 --seed 11000 --workers 2 --quiet --out $O/robot_11000
# decision time, one process, one policy at a time (quiet machine)
$G bench policies --policy s4g:$F --policy "s4g:$F?centre=0&table_mm=5&rest=0" --policy s4g:$A --decisions 30 \
    --out $O/decision_time
