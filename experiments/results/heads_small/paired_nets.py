"""Test accuracy and the best angle at the oracle points of two CNNs, paired on the same points:
`python experiments/results/heads_small/paired_nets.py [BASE MINE [TESTSET]]` (model files; by
default the 18-head and shared-head cells of runs/ablations_small). Run from the repository root
after `selfsup-grasp ablate experiments/ablations/robot_small.toml --out runs/ablations_small`
(or any table that trains both); output in paired_nets.txt."""
import sys

import numpy as np

from selfsup_grasp.evaluation.stats import PairedComparison, Rate
from selfsup_grasp.learners.pinto_gupta.jobs.tables import oracle_correct, score_model, testset_samples

cells = "runs/ablations_small/cells"
base, mine = sys.argv[1:3] if len(sys.argv) > 2 else (f"{cells}/cnn_stage0/model.pt", f"{cells}/cnn_shared/model.pt")
test = sys.argv[3] if len(sys.argv) > 3 else "runs/testset1000"
_, _, oracle = testset_samples(test)
results = []
for model in (base, mine):
    report, scores, samples, _ = score_model(model, test)
    lifts = oracle_correct(scores, samples, oracle)
    results.append((np.array(report.correct), lifts))
    print(f"{model}: test accuracy {report.accuracy}, best angle lifts at the oracle points",
          Rate(int(lifts.sum()), len(lifts)))
print("test accuracy, second vs first:", PairedComparison.of(results[0][0], results[1][0]))
print("best angle, second vs first:", PairedComparison.of(results[0][1], results[1][1]))
