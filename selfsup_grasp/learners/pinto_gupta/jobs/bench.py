"""The patch CNN's benchmark: training patches/s per preset, and its decisions (patch and dense
mode, an untrained net of each preset) through the one timing loop."""

from __future__ import annotations

import statistics
import time

from selfsup_grasp.core.angles import ANGLE_BINS
from selfsup_grasp.pipeline.bench import bench_frames, decision_times


def bench_cnn(decisions: int = 20, seed: int = 0) -> list[dict[str, float | str]]:
    """Per preset: training patches/s, and the median time of one grasp decision (MOG ROI + 800
    patches x 18 angles + choice) in patch and dense mode, on a real 5-object scene."""
    import torch

    from selfsup_grasp.learners.pinto_gupta.graspnet import GraspNet, executed_head_loss
    from selfsup_grasp.learners.pinto_gupta.policy import CnnPolicy
    from selfsup_grasp.perception.patches import patch_size_px

    torch.manual_seed(seed)
    bench = bench_frames("random_train5", frames=1, seed=seed)
    cam = bench.spec.camera
    results = []
    for preset in ("small", "paper"):
        net = GraspNet(preset)
        s = net.preset.input_px
        x, bins, labels = torch.rand(64, 3, s, s), torch.randint(0, ANGLE_BINS, (64,)), torch.randint(0, 2, (64,))
        optimiser = torch.optim.Adam(net.parameters())
        net.train()
        times = []
        for _ in range(6 if preset == "small" else 3):
            start = time.perf_counter()
            loss = executed_head_loss(net(x), bins, labels)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            times.append(time.perf_counter() - start)
        row: dict[str, float | str] = {"preset": preset, "train_patches_per_s": 64 / statistics.median(times[1:])}
        patch_px = patch_size_px(cam.intrinsics, cam.world_from_camera)
        runs = decisions if preset == "small" else max(2, decisions // 10)
        for mode in ("patch", "dense"):
            row[f"decision_ms_{mode}"] = decision_times(CnnPolicy(net, patch_px, mode=mode), bench, runs,
                                                        seed)["total_median"]
        results.append(row)
    return results
