"""How often the gripper-sensed label agrees with the simulator's truth."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.pipeline.trials import Attempt


@dataclass
class LabelNoise:
    """Counts over attempts: label (gripper-sensed) against truth (an object rose)."""

    attempts: int = 0
    invalid: int = 0
    confusion: Counter = field(default_factory=Counter)
    """(sensed, truth) -> count, valid attempts only."""
    reasons: Counter = field(default_factory=Counter)
    """Why attempts failed or were invalid."""
    seconds: float = 0.0

    def add(self, attempt: Attempt) -> None:
        o = attempt.outcome
        self.attempts += 1
        self.seconds += attempt.seconds
        if not o.valid:
            self.invalid += 1
        else:
            self.confusion[(o.success, o.lifted_truth)] += 1
        if o.reason:
            self.reasons[o.reason.split(" (")[0].split(" [")[0]] += 1

    @classmethod
    def of(cls, attempts: Iterable[Attempt]) -> "LabelNoise":
        noise = cls()
        for attempt in attempts:
            noise.add(attempt)
        return noise

    @property
    def valid(self) -> int:
        return self.attempts - self.invalid

    @property
    def success(self) -> Rate:
        return Rate(self.confusion[(True, True)] + self.confusion[(True, False)], self.valid)

    @property
    def agreement(self) -> Rate:
        return Rate(self.confusion[(True, True)] + self.confusion[(False, False)], self.valid)

    @property
    def invalid_share(self) -> Rate:
        return Rate(self.invalid, self.attempts)

    def rows(self) -> list[tuple[str, str]]:
        c = self.confusion
        return [
            ("attempts", str(self.attempts)),
            ("valid attempts", str(self.valid)),
            ("invalid share", str(self.invalid_share)),
            ("success rate (gripper-sensed)", str(self.success)),
            ("truth: an object rose", str(Rate(c[(True, True)] + c[(False, True)], self.valid))),
            ("label agrees with truth", str(self.agreement)),
            ("sensed success, nothing rose", str(c[(True, False)])),
            ("sensed failure, an object rose", str(c[(False, True)])),
            ("attempts/s (this process)", f"{self.attempts / self.seconds:.1f}" if self.seconds else "-"),
        ]
