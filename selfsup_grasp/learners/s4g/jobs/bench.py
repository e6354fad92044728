"""S4G's benchmark: label generation (scenes/min, points/s), sampling and grouping at both
presets, and a trained model's decisions through the one timing loop, by stage."""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from selfsup_grasp.pipeline.bench import bench_frames, decision_times
from selfsup_grasp.policies.registry import make_policy


def bench_s4g(config: str, scenes: int, workers: int, model: str | None, decisions: int) -> list[str]:
    """S4G's costs on this machine: label generation (scenes/min, labelled points/s, with
    `workers` processes, and what 1000 scenes would take), sampling and grouping at both
    presets, and with a model the decision time in its parts (S4G: 5,804 ms + 12.6 ms)."""
    import torch

    from selfsup_grasp.learners.s4g.jobs.label_sets import LabelSetSpec, label_stats, run_labels
    from selfsup_grasp.learners.s4g.net import PRESETS, cloud_indices

    lines = []
    if scenes:  # 0: decisions only
        label_config = replace(LabelSetSpec.load(config), scenes=scenes)
        with tempfile.TemporaryDirectory() as tmp:
            run = run_labels(label_config, Path(tmp) / "labels", progress=False, pool=workers)
            stats = dict(label_stats(Path(tmp) / "labels"))
        per_min = 60 * run.added / run.seconds
        lines.append(f"labels ({label_config.scene}, {workers} workers, {scenes} scenes): {per_min:.1f} scenes/min, "
                     f"{run.view_points / run.seconds:.0f} labelled points/s; 1000 scenes in {1000 / per_min:.1f} "
                     f"min; {stats['labelling CPU time per scene (one worker)']} CPU per scene")
    rng = np.random.default_rng(0)
    for name, preset in PRESETS.items():
        cloud = rng.uniform([-0.2, -0.2, 0.01], [0.2, 0.2, 0.1], (preset.points, 3)).astype(np.float32)
        start = time.perf_counter()
        cloud_indices(cloud, preset)  # a cloud with as many distinct points as the net's rows: the slowest
        lines.append(f"sampling + grouping ({name}: {preset.points} points, centroids {preset.centroids}, "
                     f"{preset.neighbours} neighbours): {1000 * (time.perf_counter() - start):.0f} ms")
    if model:
        torch.set_num_threads(2)
        policy = make_policy(f"s4g:{model}")
        times = decision_times(policy, bench_frames("random_test5", frames=5), decisions)
        processing, inference = times["processing_median"], times["inference_median"]
        lines.append(f"decision ({policy.net.preset.name} preset, {torch.get_num_threads()} threads, {decisions} "
                     f"decisions on random_test5): processing {processing:.1f} ms + inference {inference:.1f} ms = "
                     f"{times['total_median']:.1f} ms (medians, MOG regions included; S4G: 5,804 + 12.6 ms on its "
                     f"GPU machine)")
        lines += [f"  {k[:-len('_median')]}: {v:.1f} ms" for k, v in times.items()
                  if k.endswith("_median") and k not in ("total_median", "processing_median")]
    return lines
