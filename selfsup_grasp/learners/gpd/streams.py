"""The GPD-style learners' random streams: candidates and training.
Registered with `core.seeding.stream`, which refuses a name or tag taken already (a new
stream needs no tag: it is derived from the name; these keep the numbers their results were made with)."""

from __future__ import annotations

from selfsup_grasp.core import seeding

CANDIDATES = seeding.stream("candidates", "scene", tag=11)
"""The GPD-style candidates a training scene samples, and which of them it executes."""

CANDIDATE_TRAIN = seeding.stream("candidate_train", "epoch", tag=12)
"""The candidate classifiers' epoch shuffles."""
