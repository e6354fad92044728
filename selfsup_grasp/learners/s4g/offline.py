"""An offline metric for S4G that tracks the robot: judge a policy's chosen grasps on held-out
label sets with the labeller itself, against the complete scene the label store holds.

No physics runs, so a change to the labels, the net or the choice is judged in minutes: the
share of the policy's top grasps (Algorithm 1's kept list, best first) that the analytic
labeller finds feasible, and of its first grasp alone.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from selfsup_grasp.core.gripper import BAXTER
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.learners.s4g.label_store import LabelStore
from selfsup_grasp.learners.s4g.labels import REJECTS, LabelSettings, judge_frames


@dataclass
class OfflineResult:
    scenes: int
    top: Rate
    """Feasible grasps among every scene's kept grasps (pooled)."""
    first: Rate
    """Scenes whose first kept grasp is feasible (a scene with none counts as a miss)."""
    empty: int
    """Scenes where the policy kept no grasp."""
    rejects: dict[str, int]
    """Why the infeasible ones were rejected."""


def settings_of(identity: dict) -> LabelSettings:
    """The labeller settings a label store was made with (fields it predates take defaults; a
    store from before the executor rules was made under S4G's)."""
    stored = {"rules": "s4g", **identity.get("labels", {})}
    known = {f.name for f in fields(LabelSettings)}
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in stored.items() if k in known}
    return LabelSettings(**values)


def top_grasp_feasibility(policy, folder: str, top: int = 10, limit: int | None = None) -> OfflineResult:
    """`policy` (an S4G policy: `grasps(cloud)`) on the stored view of every scene in `folder`,
    reseeded per scene; its first `top` kept grasps judged against the complete scene."""
    if not hasattr(policy, "grasps"):
        raise ValueError(f"{policy.name}: the offline metric needs an S4G policy (one with grasps(cloud))")
    feasible = judged = first = empty = 0
    rejects = dict.fromkeys(REJECTS[1:], 0)
    with LabelStore.open(folder, readonly=True) as store:
        settings = settings_of(store.identity)
        indices = store.scene_indices()[:limit]
        for k in indices:
            a = store.scene(k).arrays
            policy.reset(k)
            if len(a["view_points"]) == 0:
                empty += 1
                continue
            _, rotations, positions, kept = policy.grasps(a["view_points"])
            kept = kept[:top]
            if not kept:
                empty += 1
                continue
            verdict, _ = judge_frames(rotations[kept], positions[kept], a["complete"], a["complete_owners"], BAXTER,
                                      settings, a.get("complete_normals"))
            feasible += int(np.sum(verdict == 0))
            judged += len(kept)
            first += int(verdict[0] == 0)
            for v in verdict[verdict > 0]:
                rejects[REJECTS[int(v)]] += 1
    return OfflineResult(len(indices), Rate(feasible, judged), Rate(first, len(indices)), empty, rejects)
