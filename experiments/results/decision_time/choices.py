"""Every decision of each policy on the same settled frames, as one digest per policy: the
action, the policy's score and every candidate score, to the bit. A speed change that keeps
the digests changed nothing a policy chooses or reports.

    python experiments/results/decision_time/choices.py POLICY [POLICY ...] > digests.json
    PYTHONPATH=/tmp/before python experiments/results/decision_time/choices.py ... > before.json

100 decisions on 20 frames of clutter_test5 (seed 7), `bench policies`' MOG regions and loop.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys

import numpy as np

from selfsup_grasp.pipeline.bench import bench_frames
from selfsup_grasp.pipeline.trials import observe
from selfsup_grasp.policies.base import decide
from selfsup_grasp.policies.registry import make_policy


def digest(policy_spec: str, frames, decisions: int = 100, seed: int = 7) -> dict[str, object]:
    policy = make_policy(policy_spec)
    policy.reset(seed)
    h, candidates, acted = hashlib.sha256(), 0, 0
    for i in range(decisions):
        frame = frames.frames[i % len(frames.frames)]
        _, regions = frames.background.regions(frame.rgb)
        decision = decide(policy, observe(frame, frames.spec.camera, frames.spec.reach_bounds,
                                          [r.mask for r in regions]))
        action = None if decision.action is None else dataclasses.astuple(decision.action)
        h.update(repr((action, decision.score, decision.reason)).encode())
        for array in (decision.candidates, decision.candidate_scores):
            if array is not None:
                h.update(np.ascontiguousarray(array).tobytes())
        candidates += 0 if decision.candidate_scores is None else decision.candidate_scores.size
        acted += decision.action is not None
    return {"digest": h.hexdigest()[:16], "actions": acted, "candidate_scores": candidates}


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    threadpool_limits(1, user_api="blas")  # as the command line runs them
    frames = bench_frames("clutter_test5", 20, 7)
    json.dump({spec: digest(spec, frames) for spec in sys.argv[1:]}, sys.stdout, indent=1)
    print()
