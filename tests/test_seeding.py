"""Every named random stream is distinct from every other (legacy overlaps listed, and only those)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from selfsup_grasp.core import seeding


def canonical(words: list[int]) -> tuple[int, ...]:
    """What SeedSequence really seeds from: 32-bit words, trailing zeros dropped."""
    state = np.random.SeedSequence(words)
    return tuple(int(w) for w in state.generate_state(4))


def test_streams_have_unique_names_and_tags():
    """Every floor's and every learner's (their own modules register them), none taken twice."""
    names = {s.name for s in seeding.streams()}
    assert {"scene", "episode_policy", "testset_draw", "s4g_object", "candidates"} <= names
    with pytest.raises(ValueError, match="tag 11 is 'candidates'"):
        seeding.stream("mine", tag=11)
    with pytest.raises(ValueError, match="'candidates' is named already"):
        seeding.stream("candidates", "scene")
    # a new learner's stream needs no number: its tag comes from its name, the same every run
    tag = seeding.name_tag("newlearner_points")
    assert tag == seeding.name_tag("newlearner_points") != seeding.name_tag("newlearner_epoch")
    assert 14 < tag < 2**31 and tag not in {s.tag for s in seeding.streams()}
    names = [s.name for s in seeding.streams()]
    tags = [s.tag for s in seeding.streams() if s.tag is not None]
    assert len(set(names)) == len(names) and len(set(tags)) == len(tags)


def test_no_two_streams_share_entropy_but_the_listed_legacy_pairs():
    seen: dict[tuple[int, ...], set[str]] = {}
    for stream in seeding.streams():
        grids = [range(0, 24)] * len(stream.indices)
        for seed in (0, 1, 7, 1000):
            for indices in itertools.product(*grids):
                seen.setdefault(canonical(stream.entropy(seed, *indices)), set()).add(stream.name)
    overlaps = {frozenset(pair) for names in seen.values() for pair in itertools.combinations(sorted(names), 2)}
    assert overlaps == set(seeding.LEGACY_OVERLAPS)
    legacy = {s.name for s in seeding.streams() if s.tag is None}
    assert all(pair <= legacy for pair in overlaps)  # no new stream overlaps anything


def test_legacy_streams_keep_the_layouts_that_made_the_committed_results():
    assert seeding.SCENE.entropy(3, 5) == [3, 5, 0] and seeding.GRASPS.entropy(3, 5) == [3, 5, 1]
    assert seeding.BACKGROUND.entropy(3) == [3, 2**32] and seeding.SPLIT.entropy(3) == [3, 7]
    assert seeding.EPOCH.entropy(3, 4) == [3, 4]


def test_out_of_range_seed_or_index_is_refused():
    with pytest.raises(ValueError, match="seed must be in"):
        seeding.EPISODE_POLICY.rng(-1, 0)
    with pytest.raises(ValueError, match="episode must be in"):
        seeding.EPISODE_POLICY.rng(0, 2**31)
    with pytest.raises(ValueError, match="drawn per"):
        seeding.SCENE.rng(0)
