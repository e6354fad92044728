"""How often the gripper-sensed label agrees with the simulator's truth, and a picture of the
random grasps it counts."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.pipeline.trials import Attempt, random_attempts, settle_scene
from selfsup_grasp.sim.scene import SceneSpec, World
from selfsup_grasp.viz import GREEN, RED, draw_grasp, save_rgb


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


def measure_label_noise(scene: SceneSpec, attempts: int, per_scene: int, seed: int,
                        progress: bool = True) -> LabelNoise:
    """Random grasps at objects, each gripper-sensed label counted against the simulator's truth."""
    from tqdm import tqdm

    scenes = -(-attempts // per_scene)
    world = World(scene)
    noise = LabelNoise()
    bar = tqdm(total=scenes * per_scene, unit="try", desc="label noise", mininterval=1.0, disable=not progress)
    try:
        for attempt in random_attempts(world, seed, scenes, per_scene):
            noise.add(attempt)
            bar.update()
            if attempt.attempt_index == per_scene - 1:
                bar.set_postfix(success=f"{noise.success.value:.2f}", agree=f"{noise.agreement.value:.3f}",
                                refresh=False)
    finally:
        bar.close()
        world.close()
    return noise


def random_grasps_picture(scene: SceneSpec, seed: int, attempts: int, out: str | Path) -> tuple[Path, int, int]:
    """A head-camera image of one settled scene with random grasps drawn (green: the gripper
    sensed success, red: failure); returns (path, grasps, successes)."""
    world = World(scene)
    try:
        image = settle_scene(world, seed, 0).frame.rgb.copy()
        tried = list(random_attempts(world, seed, 1, attempts))
        for attempt in tried:
            o = attempt.outcome
            draw_grasp(image, scene.camera.intrinsics, scene.camera.world_from_camera, o.pose.position,
                       o.pose.rotation, GREEN if o.success else RED, world.gripper.spec)
    finally:
        world.close()
    return save_rgb(out, image, scale=2), len(tried), sum(a.outcome.success for a in tried)
