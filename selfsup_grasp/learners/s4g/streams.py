"""S4G's random streams: its label sets, training and calibration draws.
Registered with `core.seeding.stream`, which refuses a name or tag taken already (a new
stream needs no tag: it is derived from the name; these keep the numbers their results were made with)."""

from __future__ import annotations

from selfsup_grasp.core import seeding

S4G_POINTS = seeding.stream("s4g_points", "scene", tag=7)
"""Which view points of a labelled scene the S4G net sees (its input sample)."""

S4G_EPOCH = seeding.stream("s4g_epoch", "epoch", tag=8)
"""An S4G training epoch's shuffle and rotations about the vertical."""

S4G_REJECTS = seeding.stream("s4g_rejects", "scene", tag=9)
"""Which rejected candidate frames a label set keeps for the analytic-vs-physical table."""

S4G_OBJECT = seeding.stream("s4g_object", "object", tag=10)
"""An object's surface sample and contact pairs (seed 0, index: a hash of its name and scale)."""

S4G_CALIBRATION = seeding.stream("s4g_calibration", "scene", tag=13)
"""The uniformly sampled frames of a labeller-calibration scene (`s4g agreement --scene`)."""
