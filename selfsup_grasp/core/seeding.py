"""Every random stream of the project, named in one place.

A stream is a `numpy.random.Generator` seeded from (a run's seed, the stream's indices, its
tag). NumPy's `SeedSequence` reads its entropy as 32-bit words and ignores trailing zero
words, so `[seed, 7]`, `[seed, 7, 0]` and `[seed, 2**32]` == `[seed, 0, 1]` are easy to
collide by accident. New streams therefore end in `(TAG_WORD, k)`: a word no seed or index
may reach, then a tag unique to the stream; two such streams can never share entropy, nor
share it with a legacy stream (a test checks over a grid of seeds and indices).

Legacy streams keep the layout the committed trials and tables were made with (changing
them would change every campaign, split and trained net); where two of them overlap the
overlap is listed in `LEGACY_OVERLAPS`, and a test holds the list to what it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TAG_WORD = 0x5EED_0000
"""Marks a non-legacy stream; seeds and indices must stay below it (checked)."""
LIMIT = 2**31


@dataclass(frozen=True)
class Stream:
    """A named random stream: `indices` name what it is drawn per (scene, episode, epoch, ...)."""

    name: str
    indices: tuple[str, ...]
    tag: int | None
    """Unique tag of a new stream; None for a legacy stream (see `legacy`)."""
    legacy: tuple[int | str, ...] = ()
    """Legacy layout after the seed: index names and literal words, e.g. ('scene', 1)."""

    def entropy(self, seed: int, *indices: int) -> list[int]:
        """The words this stream seeds from, for a run's `seed` and its indices."""
        if len(indices) != len(self.indices):
            raise ValueError(f"stream {self.name!r} is drawn per {self.indices}, got indices {indices}")
        for what, value in zip(("seed", *self.indices), (seed, *indices)):
            if not 0 <= int(value) < LIMIT:
                raise ValueError(f"stream {self.name!r}: {what} must be in [0, 2**31), got {value}")
        if self.tag is None:
            named = dict(zip(self.indices, indices))
            return [int(seed), *(int(named[w]) if isinstance(w, str) else w for w in self.legacy)]
        return [int(seed), *map(int, indices), TAG_WORD, self.tag]

    def rng(self, seed: int, *indices: int) -> np.random.Generator:
        return np.random.default_rng(self.entropy(seed, *indices))


def _new(name: str, tag: int, *indices: str) -> Stream:
    return Stream(name, indices, tag)


def _legacy(name: str, indices: tuple[str, ...], *layout: int | str) -> Stream:
    return Stream(name, indices, None, layout)


# Legacy layouts: these made the committed campaigns, test sets and nets.
SCENE = _legacy("scene", ("scene",), "scene", 0)
"""A scene's objects, drop poses, colours and sensor noise."""
GRASPS = _legacy("grasps", ("scene",), "scene", 1)
"""A scene's trials: regions, points and angles drawn by the collecting policy."""
BACKGROUND = _legacy("background", (), 2**32)
"""Sensor noise of the empty-table frames the MOG background model learns from."""
SPLIT = _legacy("split", (), 7)
"""Train/validation split by scene (training, and the baselines' validation)."""
EPOCH = _legacy("epoch", ("epoch",), "epoch")
"""A training epoch's shuffle and augmentation."""

# New streams: provably distinct from each other and from every legacy stream.
TESTSET_DRAW = _new("testset_draw", 1)
"""The test set's balanced subsample and its oracle points."""
CHOSEN_TESTSET = _new("chosen_testset", 2)
"""The balanced draw of grasps a net chose (the stages table's second test set)."""
PRETRAIN = _new("pretrain", 3)
"""Patches of the MOG-foreground pretraining proxy."""
MAX_TRAIN = _new("max_train", 4)
"""Which training points a data-size cell keeps."""
EPISODE_POLICY = _new("episode_policy", 5, "episode")
"""A policy's own draws within one robot-test episode (single grasp or clutter removal)."""
TRAIN_SUBSAMPLE = _new("train_subsample", 6)
"""`baselines --max-train`: which training points the baselines keep."""

S4G_POINTS = _new("s4g_points", 7, "scene")
"""Which view points of a labelled scene the S4G net sees (its input sample)."""
S4G_EPOCH = _new("s4g_epoch", 8, "epoch")
"""An S4G training epoch's shuffle and rotations about the vertical."""
S4G_REJECTS = _new("s4g_rejects", 9, "scene")
"""Which rejected candidate frames a label set keeps for the analytic-vs-physical table."""
S4G_OBJECT = _new("s4g_object", 10, "object")
"""An object's surface sample and contact pairs (seed 0, index: a hash of its name and scale)."""
CANDIDATES = _new("candidates", 11, "scene")
"""The GPD-style candidates a training scene samples, and which of them it executes."""
CANDIDATE_TRAIN = _new("candidate_train", 12, "epoch")
"""The candidate classifiers' epoch shuffles."""
S4G_CALIBRATION = _new("s4g_calibration", 13, "scene")
"""The uniformly sampled frames of a labeller-calibration scene (`s4g agreement --scene`)."""

STREAMS: tuple[Stream, ...] = (SCENE, GRASPS, BACKGROUND, SPLIT, EPOCH, TESTSET_DRAW, CHOSEN_TESTSET, PRETRAIN,
                               MAX_TRAIN, EPISODE_POLICY, TRAIN_SUBSAMPLE, S4G_POINTS, S4G_EPOCH, S4G_REJECTS,
                               S4G_OBJECT, CANDIDATES, CANDIDATE_TRAIN, S4G_CALIBRATION)

LEGACY_OVERLAPS: frozenset[frozenset[str]] = frozenset({
    frozenset({"scene", "split"}),       # [seed, 7, 0] == [seed, 7]: scene 7 of a campaign with the run's seed
    frozenset({"scene", "epoch"}),       # [seed, k, 0] == [seed, k]: scene k and epoch k
    frozenset({"split", "epoch"}),       # epoch 7
    frozenset({"grasps", "background"}),  # [seed, 2**32] == [seed, 0, 1]: scene 0's grasps
})
"""Overlaps among legacy streams, kept so that results stay identical (each needs the same
seed value in both places, which only the tests' grids bring together on purpose)."""


def stage_seed(seed: int, stage: int) -> int:
    """Campaign seed of stage `stage` of a staged run (legacy: seed + 1000 k)."""
    return seed + 1000 * stage


def policy_test_seed(seed: int) -> int:
    """Campaign seed of the stages table's novel-object policy trials (legacy: test seed + 500)."""
    return seed + 500
