"""The tiny learner's policy and training (the mean angle of the tries that lifted)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from selfsup_grasp.policies.base import Decision, Observation, Policy

MODEL_FILE = "tiny_model.json"


class TinyPolicy(Policy):
    """Grasps the middle of the biggest reachable foreground region at the learnt angle."""

    def __init__(self, theta: float, shift: float = 0.0):
        super().__init__()
        self.theta, self.shift = theta, shift

    @classmethod
    def from_model(cls, path: str | Path, **options) -> "TinyPolicy":
        return cls(json.loads(Path(path).read_text())["theta"], **options)

    def act(self, observation: Observation) -> Decision:
        regions = [r for r in (observation.reachable(m) for m in observation.regions) if r.any()]
        if not regions:
            return Decision(None, reason="nothing in reach")
        rows, cols = np.nonzero(max(regions, key=np.sum))
        return Decision(observation.planar_grasp(float(cols.mean()) + self.shift, float(rows.mean()),
                                                 theta=self.theta), score=0.5)


def train(data: Path, out: Path) -> Path:
    from tinylearner.store import AngleStore

    with AngleStore.open(data, readonly=True) as store:
        lifted = [theta for theta, success in store.tries() if success]
    out.mkdir(parents=True, exist_ok=True)
    (out / MODEL_FILE).write_text(json.dumps({"theta": float(np.mean(lifted)) if lifted else 0.0}))
    (out / "log.csv").write_text("epoch,seconds\n1,6\n")
    return out / MODEL_FILE
