"""S4G's random streams: its label sets, training and calibration draws.
Registered with `core.seeding.stream`, which refuses a name or tag taken already."""

from __future__ import annotations

from selfsup_grasp.core import seeding

S4G_POINTS = seeding.stream("s4g_points", 7, "scene")
"""Which view points of a labelled scene the S4G net sees (its input sample)."""

S4G_EPOCH = seeding.stream("s4g_epoch", 8, "epoch")
"""An S4G training epoch's shuffle and rotations about the vertical."""

S4G_REJECTS = seeding.stream("s4g_rejects", 9, "scene")
"""Which rejected candidate frames a label set keeps for the analytic-vs-physical table."""

S4G_OBJECT = seeding.stream("s4g_object", 10, "object")
"""An object's surface sample and contact pairs (seed 0, index: a hash of its name and scale)."""

S4G_CALIBRATION = seeding.stream("s4g_calibration", 13, "scene")
"""The uniformly sampled frames of a labeller-calibration scene (`s4g agreement --scene`)."""
