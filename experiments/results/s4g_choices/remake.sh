#!/usr/bin/env bash
# The S4G net taught the nearest of each point's 8 choices (issue 34): label sets, the net, its
# held-out and robot figures, pile / packed. The paired baseline is the net taught the target alone
# (--choices 1): on these label sets it is the committed net of ../s4g_executor, bit for bit (its
# first epochs' log rows are checked against ../s4g_executor/net/training_log.csv).
set -euo pipefail
G=${SELFSUP_GRASP:-selfsup-grasp}
R=runs/s4g_k8
O=experiments/results/s4g_choices
$G s4g labels experiments/s4g/labels_mix_small.toml --out $R/mix --quiet          # 400 scenes, ~17 min on 2 cores
$G s4g labels experiments/s4g/labels_novel.toml --out $R/novel --quiet
$G s4g labels experiments/s4g/labels_novel_test.toml --out $R/novel_test --quiet
$G s4g labels experiments/s4g/labels_novel1_test.toml --out $R/novel1_test --quiet
$G s4g train --labels $R/mix --val $R/novel --out $R/net_k8 --quiet                 # 80 epochs, ~27 min
$G s4g train --labels $R/mix --val $R/novel --out $R/net_k1 --choices 1 --epochs 2 --quiet   # the reproduction check
for t in novel_test novel1_test; do
    $G s4g evaluate $R/net_k8/model.pt --labels $R/$t --out $O/net_k8/heldout_$t
done
cp $R/net_k8/log.csv $O/net_k8/training_log.csv; cp $R/net_k8/curve.png $O/net_k8/training_curve.png
# robot: one grasp per scene, 200 scenes per kind; seed 7000 no S4G choice was made on, and 5000, the
# scenes of ../s4g_executor/robot (its "?min_width_mm=38" row is today's default policy)
for s in 7000 5000; do
    $G grasp --policy s4g:$R/net_k8/model.pt --scene random_test1 --scene random_test5 --trials 200 --seed $s \
        --workers 2 --quiet --out $O/robot_$s
done
$G compare experiments/compare/giga_small_s4g_choices_remade.toml --out runs/giga_s4g_choices_small --workers 2
cp runs/giga_s4g_choices_small/{giga,comparison,taxonomy}.{md,csv} $O/giga_net/
$G compare experiments/compare/s4g_small_choices_remade.toml --out runs/compare_s4g_choices_small --workers 2
cp runs/compare_s4g_choices_small/comparison.{md,csv} $O/compare/
