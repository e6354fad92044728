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


def bench_s4g(config: str, scenes: int, workers: int, model: str | None, decisions: int,
              train_labels: str | None = None, steps: int = 60) -> list[str]:
    """S4G's costs on this machine: label generation (scenes/min, labelled points/s, with
    `workers` processes, and what 1000 scenes would take), sampling and grouping at both
    presets, with a model the decision time in its parts (S4G: 5,804 ms + 12.6 ms), and with a
    label set the training speed at each precision."""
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
    if train_labels:
        lines += training_speed(train_labels, steps)
    return lines


def training_speed(labels: str, steps: int, threads: int = 2, rounds: int = 5) -> list[str]:
    """Scenes per second of `s4g train`'s step (batch, forward, loss, backward, Adam) at the
    small preset and batch 2, on a label set's first 2 x `steps` scenes; each precision's steps
    run in turn, `rounds` times, and the median round counts (a busy machine slows both alike)."""
    import torch

    from selfsup_grasp.learners.s4g.data import load_clouds, make_batch
    from selfsup_grasp.learners.s4g.net import S4GNet, s4g_loss
    from selfsup_grasp.learners.s4g.settings import PRECISIONS

    torch.set_num_threads(threads)
    data = load_clouds([labels], "small", 2 * steps)
    order = np.random.default_rng(0).permutation(len(data))
    batches = [make_batch(data, order[b:b + 2], np.random.default_rng(b)) for b in range(0, len(data) - 1, 2)]
    nets = {}
    for precision in PRECISIONS:
        torch.manual_seed(0)
        net = S4GNet("small", "anchored")
        nets[precision] = (net, torch.optim.Adam(net.parameters(), lr=1e-3))

    def run(precision: str, count: int) -> float:
        net, optimiser = nets[precision]
        start = time.perf_counter()
        for b in range(count):
            xyz, idx, classes, scores, rotations, offsets, real, normals, weights = batches[b % len(batches)]
            with torch.autocast("cpu", torch.bfloat16, enabled=precision == "bfloat16"):
                out = net(xyz, idx, normals)
            loss, _ = s4g_loss(out, classes, scores, rotations, offsets, real, weights)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        return time.perf_counter() - start

    for precision in PRECISIONS:
        run(precision, 3)  # warm-up
    seconds = {p: float(np.median([run(p, len(batches)) for _ in range(rounds)])) for p in PRECISIONS}
    return [f"training step ({precision}, small preset, batch 2, {threads} threads, {len(data)} scenes of {labels}, "
            f"median of {rounds} rounds): {2 * len(batches) / seconds[precision]:.1f} scenes/s, "
            f"{1000 * seconds[precision] / len(batches):.1f} ms per step" for precision in PRECISIONS]
