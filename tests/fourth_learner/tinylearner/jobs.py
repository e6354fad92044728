"""The tiny learner's simulator job (tries on settled scenes, on the pool, resumable) and its
table kind."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from selfsup_grasp.core.config import to_dict
from selfsup_grasp.perception.depth import depth_foreground
from selfsup_grasp.pipeline.scene_jobs import run_scene_job
from selfsup_grasp.pipeline.tables import AblationSpec, Cells, TableResult, rate_text, section, table
from selfsup_grasp.pipeline.trials import attempt_from_state, observe, settle_scene
from selfsup_grasp.pipeline.workers import Pool
from selfsup_grasp.sim.scene import SceneSpec, World
from tinylearner.policy import train
from tinylearner.store import AngleStore


@dataclass(frozen=True)
class TinyData:
    scene: str = "exact_box_cylinder"
    scenes: int = 2
    angles: int = 3
    seed: int = 0


class TinyWorker:
    def __init__(self, config: TinyData):
        self.config, self.world = config, World(SceneSpec.load(config.scene))

    def run(self, index: int) -> tuple[int, list[tuple[float, bool]]]:
        settled = settle_scene(self.world, self.config.seed, index)
        camera = self.world.spec.camera
        mask = depth_foreground(settled.frame.depth, camera)
        observation = observe(settled.frame, camera, self.world.spec.reach_bounds, [mask])
        rows, cols = np.nonzero(observation.reachable(mask))
        tries = []
        for theta in np.linspace(0, np.pi, self.config.angles, endpoint=False) if len(rows) else []:
            grasp = observation.planar_grasp(float(cols.mean()), float(rows.mean()), float(theta))
            tries.append((float(theta), bool(attempt_from_state(self.world, settled, grasp).success)))
        self.world.discard(settled.state)
        return index, tries

    def close(self) -> None:
        self.world.close()


def collect(config: TinyData, out: Path, pool: Pool | int = 1, progress: bool = False) -> int:
    identity = to_dict(config)
    with AngleStore.resume_or_create(Path(out), identity, identity) as store:
        tasks = [k for k in range(config.scenes) if k not in set(store.scene_indices())]
        run_scene_job(store, TinyWorker, config, tasks, pool, lambda result: store.add_scene(*result),
                      total=config.scenes, done=config.scenes - len(tasks), desc="tiny", unit="scene",
                      progress=progress)
        return store.attempts()


@section("tiny")
@dataclass(frozen=True)
class TinySettings:
    test_scene: str = "exact_box_cylinder"
    trials: int = 2
    seed: int = 5000


@table("tiny_vs_random", notes="The tiny learner against random grasps, one grasp per scene.")
def tiny_table(spec: AblationSpec, cells: Cells, paper: dict[str, str]) -> TableResult:
    settings = spec.section("tiny")
    data = cells.out / "cells" / "tiny_data"
    cells.cached(data, {"data": to_dict(TinyData(seed=spec.seed))},
                 lambda: collect(TinyData(seed=spec.seed), data, cells.pool))
    model = train(data, cells.out / "cells" / "tiny_model")
    tiny = cells.policy_grasps("tiny:{model}", model, settings.test_scene, settings.trials, settings.seed)
    rand = cells.random_grasps(settings.test_scene, settings.trials, settings.seed)
    return TableResult(["policy", "success"], [("tiny", rate_text(tiny)), ("random", rate_text(rand))])
