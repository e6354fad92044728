"""Pinto-Gupta's random streams: its test set, pretraining and training draws.
Registered with `core.seeding.stream`, which refuses a name or tag taken already."""

from __future__ import annotations

from selfsup_grasp.core import seeding

TESTSET_DRAW = seeding.stream("testset_draw", 1)
"""The test set's balanced subsample and its oracle points."""

CHOSEN_TESTSET = seeding.stream("chosen_testset", 2)
"""The balanced draw of grasps a net chose (the stages table's second test set)."""

PRETRAIN = seeding.stream("pretrain", 3)
"""Patches of the MOG-foreground pretraining proxy."""

MAX_TRAIN = seeding.stream("max_train", 4)
"""Which training points a data-size cell keeps."""

TRAIN_SUBSAMPLE = seeding.stream("train_subsample", 6)
"""`baselines --max-train`: which training points the baselines keep."""
