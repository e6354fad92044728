"""Pinto-Gupta's random streams: its test set, pretraining and training draws.
Registered with `core.seeding.stream`, which refuses a name or tag taken already (a new
stream needs no tag: it is derived from the name; these keep the numbers their results were made with)."""

from __future__ import annotations

from selfsup_grasp.core import seeding

TESTSET_DRAW = seeding.stream("testset_draw", tag=1)
"""The test set's balanced subsample and its oracle points."""

CHOSEN_TESTSET = seeding.stream("chosen_testset", tag=2)
"""The balanced draw of grasps a net chose (the stages table's second test set)."""

PRETRAIN = seeding.stream("pretrain", tag=3)
"""Patches of the MOG-foreground pretraining proxy."""

MAX_TRAIN = seeding.stream("max_train", tag=4)
"""Which training points a data-size cell keeps."""

TRAIN_SUBSAMPLE = seeding.stream("train_subsample", tag=6)
"""`baselines --max-train`: which training points the baselines keep."""
