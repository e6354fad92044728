"""The GPD-style learners' random streams: candidates and training.
Registered with `core.seeding.stream`, which refuses a name or tag taken already."""

from __future__ import annotations

from selfsup_grasp.core import seeding

CANDIDATES = seeding.stream("candidates", 11, "scene")
"""The GPD-style candidates a training scene samples, and which of them it executes."""

CANDIDATE_TRAIN = seeding.stream("candidate_train", 12, "epoch")
"""The candidate classifiers' epoch shuffles."""
