"""Benchmarks that print figures (speed is measured here, never asserted by a test)."""

from __future__ import annotations

import statistics
import time

import numpy as np

from selfsup_grasp.sim.scene import SceneSpec, World
from selfsup_grasp.trials import random_attempts, scene_rng


def bench_sim(scene: SceneSpec, scenes: int, per_scene: int, seed: int = 0,
              renders: int = 20) -> dict[str, float | str]:
    """Lift-labelled attempts/s with and without scene reuse, and render time per frame."""
    world = World(scene)
    try:
        figures: dict[str, float | str] = {"objects_per_scene": float(np.mean(scene.objects.count))}
        for reuse in (True, False):
            start = time.perf_counter()
            n = sum(1 for _ in random_attempts(world, seed, scenes, per_scene, reuse=reuse))
            figures[f"attempts_per_s_{'reuse' if reuse else 'no_reuse'}"] = n / (time.perf_counter() - start)
        world.sample_scene(scene_rng(seed, 0))
        times = []
        for _ in range(renders):
            start = time.perf_counter()
            world.render()
            times.append(time.perf_counter() - start)
        figures["render_ms"] = 1000 * statistics.median(times)
        figures["renderer"] = world.renderer.name
        return figures
    finally:
        world.close()
