"""Every random stream of the project, each named once: the ones every floor shares here, a
learner's own in its folder (`learners/<name>/streams.py`), all registered through `stream` so
that no name or tag is taken twice (`streams()` holds them all, the learners' included).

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


_STREAMS: dict[str, Stream] = {}


def _registered(stream: Stream) -> Stream:
    if stream.name in _STREAMS:
        raise ValueError(f"random stream {stream.name!r} is named already")
    taken = {s.tag: s.name for s in _STREAMS.values() if s.tag is not None}
    if stream.tag is not None and stream.tag in taken:
        raise ValueError(f"random stream {stream.name!r}: tag {stream.tag} is {taken[stream.tag]!r}'s")
    _STREAMS[stream.name] = stream
    return stream


def stream(name: str, *indices: str, tag: int | None = None) -> Stream:
    """A new stream, registered, `indices` what it is drawn per: its tag derived from its name
    (`name_tag`), so a new learner names its streams (`"<learner>_<what>"`) and needs no free
    number; registration refuses a name or tag taken already. `tag` is for the streams numbered
    by hand before (1-14), whose draws made the committed results."""
    return _registered(Stream(name, indices, name_tag(name) if tag is None else tag))


def name_tag(name: str) -> int:
    """A stream's tag from its name: 28 bits of its content hash, above the numbered ones."""
    from selfsup_grasp.core.files import Digest

    return 1024 + int(Digest(f"stream:{name}").hex(7), 16)


def _legacy(name: str, indices: tuple[str, ...], *layout: int | str) -> Stream:
    return _registered(Stream(name, indices, None, layout))


def streams() -> tuple[Stream, ...]:
    """Every registered stream, the learners' included (their plugins import their streams)."""
    from selfsup_grasp.core.plugins import load_plugins

    load_plugins()
    return tuple(_STREAMS.values())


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
EPISODE_POLICY = stream("episode_policy", "episode", tag=5)
"""A policy's own draws within one robot-test episode (single grasp or clutter removal)."""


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
