"""The held-out test set: random trials on novel objects, balanced, with oracle labels.

As in the paper, a campaign on the novel objects only (never in any training set) is
balanced between successes and failures by random subsampling. Because the simulator can
replay a scene, each of a subset of test points is also tried at all 18 angles from the
same settled scene (the oracle): how often the net's best angle really succeeds can then be
set against the best any angle could do at the same points.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from selfsup_grasp.core.angles import ANGLE_BINS, bin_centre
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.files import atomic_path, write_json_atomic
from selfsup_grasp.core.grasps import PlanarGrasp
from selfsup_grasp.data.testsets import ORACLE_FILE, TESTSET_FILE
from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.learners.pinto_gupta import streams
from selfsup_grasp.pipeline.campaign import CampaignSpec, run_campaign
from selfsup_grasp.pipeline.scene_jobs import run_tasks
from selfsup_grasp.pipeline.trials import attempt_from_state, settle_scene
from selfsup_grasp.pipeline.workers import Pool
from selfsup_grasp.sim.scene import World


def build_testset(campaign: CampaignSpec, out: str | Path, size: int, oracle_points: int, seed: int = 0,
                  progress: bool = True, pool: Pool | int = 1) -> dict:
    """Collect (or resume) the novel-object campaign, balance it, compute oracle labels, on `pool`."""
    out = Path(out)
    spec = campaign.scene_spec()
    if spec.objects.source == "random_urdfs" and spec.objects.split != "test" and not spec.exact_objects:
        raise ConfigError(f"test-set campaign {campaign.name!r} draws {spec.objects.split!r} objects; "
                          f"the test set must be novel objects (split = 'test')")
    run_campaign(campaign, out / "campaign", progress=progress, pool=pool)
    index_path = out / TESTSET_FILE
    if index_path.exists():
        index = json.loads(index_path.read_text())
    else:
        with TrialStore.open(out / "campaign" / DB_NAME, readonly=True) as store:
            t = store.trials("valid = 1")
        rng = streams.TESTSET_DRAW.rng(seed)
        chosen = t["trial_id"][balanced_draw(t["success"] == 1, rng, size // 2)]
        oracle = np.sort(rng.choice(chosen, min(oracle_points, len(chosen)), replace=False))
        index = {"campaign": "campaign", "seed": seed, "size": int(len(chosen)), "positives": len(chosen) // 2,
                 "negatives": len(chosen) // 2, "trial_ids": chosen.tolist(), "oracle_trial_ids": oracle.tolist(),
                 "campaign_config": campaign.identity()}
        write_json_atomic(index_path, index, indent=1)
    if not (out / ORACLE_FILE).exists() and index["oracle_trial_ids"]:
        outcomes = oracle_outcomes(campaign, out / "campaign", index["oracle_trial_ids"], progress, pool)
        with atomic_path(out / ORACLE_FILE) as tmp:
            np.savez(tmp, trial_id=np.array(index["oracle_trial_ids"]), success=outcomes)
    return index


def balanced_draw(labels: np.ndarray, rng: np.random.Generator, half: int | None = None) -> np.ndarray:
    """Sorted indices of as many successes as failures (`half` of each at most), drawn at random:
    how the paper balances its test set."""
    wins, losses = np.flatnonzero(labels), np.flatnonzero(~np.asarray(labels, bool))
    half = min(len(wins), len(losses), len(labels) if half is None else half)
    return np.sort(np.r_[rng.choice(wins, half, replace=False), rng.choice(losses, half, replace=False)])


class OracleReplayer:
    """Replays every bin-centre angle at a scene's test points, from the settled scene."""

    def __init__(self, campaign: CampaignSpec):
        self.campaign, self.world = campaign, World(campaign.scene_spec())

    def run(self, task: tuple[int, list[tuple[int, float, float, float, float]]]) -> list[tuple[int, list[int]]]:
        scene_index, points = task
        scene = settle_scene(self.world, self.campaign.seed, scene_index)
        results = []
        for trial_id, u, v, x, y in points:
            row = [int(attempt_from_state(self.world, scene, PlanarGrasp(u, v, x, y, float(bin_centre(b)))).success)
                   for b in range(ANGLE_BINS)]
            results.append((trial_id, row))
        self.world.discard(scene.state)
        return results

    def close(self) -> None:
        self.world.close()


def oracle_outcomes(campaign: CampaignSpec, folder: Path, trial_ids: list[int], progress: bool = True,
                    pool: Pool | int = 1) -> np.ndarray:
    """Success of all 18 bin-centre angles at each test point, replayed from its scene."""
    with TrialStore.open(folder / DB_NAME, readonly=True) as store:
        t = store.trials(f"trial_id IN ({','.join(map(str, trial_ids))})")
    by_scene: dict[int, list] = {}
    for i in range(len(t["trial_id"])):
        by_scene.setdefault(int(t["scene_index"][i]), []).append(
            (int(t["trial_id"][i]), float(t["u"][i]), float(t["v"][i]), float(t["x"][i]), float(t["y"][i])))
    tasks = sorted(by_scene.items())
    results: dict[int, list[int]] = {}
    for rows in run_tasks(OracleReplayer, campaign, tasks, pool, desc="oracle", unit="try", progress=progress,
                          total=len(trial_ids) * ANGLE_BINS, units=lambda rows: len(rows) * ANGLE_BINS, leave=True):
        results.update(rows)
    return np.array([results[i] for i in trial_ids], dtype=np.int8)
