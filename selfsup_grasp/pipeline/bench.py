"""Benchmarks that print figures (speed is measured here, never asserted by a test)."""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from selfsup_grasp.core import seeding
from selfsup_grasp.core.angles import ANGLE_BINS
from selfsup_grasp.pipeline.trials import random_attempts
from selfsup_grasp.sim.scene import SceneSpec, World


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
        world.sample_scene(seeding.SCENE.rng(seed, 0))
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


def bench_policy(decisions: int = 20, seed: int = 0) -> list[dict[str, float | str]]:
    """Per preset: training patches/s, and the time of one grasp decision (MOG ROI + 800
    patches x 18 angles + choice) in patch and dense mode, on a real 5-object scene."""
    import torch

    from selfsup_grasp.learners.pinto_gupta.graspnet import GraspNet, executed_head_loss
    from selfsup_grasp.learners.pinto_gupta.policy import CnnPolicy
    from selfsup_grasp.perception.patches import patch_size_px
    from selfsup_grasp.perception.roi import RoiSettings
    from selfsup_grasp.pipeline.trials import learn_background, observe, settle_scene
    from selfsup_grasp.policies.base import decide

    torch.manual_seed(seed)
    scene = SceneSpec.load("random_train5")
    world = World(scene)
    background = learn_background(world, RoiSettings(), seeding.BACKGROUND.rng(seed))
    frame = settle_scene(world, seed, 0).frame
    cam = scene.camera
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
        for mode in ("patch", "dense"):
            policy = CnnPolicy(net, patch_px, mode=mode)
            policy.reset(seed)
            times = []
            for _ in range(decisions if preset == "small" else max(2, decisions // 10)):
                start = time.perf_counter()
                _, regions = background.regions(frame.rgb)
                decide(policy, observe(frame, cam, scene.reach_bounds, [r.mask for r in regions]))
                times.append(time.perf_counter() - start)
            row[f"decision_ms_{mode}"] = 1000 * statistics.median(times)
        results.append(row)
    world.close()
    return results


def bench_policies(specs: list[str], scene: str = "random_test5", frames: int = 5, decisions: int = 10,
                   seed: int = 0) -> list[dict[str, float | str]]:
    """Per policy spec: decision time on real frames (MOG regions included), processing and
    inference apart, median and 90th percentile (ms), same frames and threads for every policy."""
    from selfsup_grasp.perception.roi import RoiSettings
    from selfsup_grasp.pipeline.trials import learn_background, observe, settle_scene
    from selfsup_grasp.policies.base import decide
    from selfsup_grasp.policies.registry import make_policy

    spec = SceneSpec.load(scene)
    world = World(spec)
    background = learn_background(world, RoiSettings(), seeding.BACKGROUND.rng(seed))
    frames_ = []
    for k in range(frames):
        settled = settle_scene(world, seed, k)
        frames_.append(settled.frame)
        world.discard(settled.state)
    world.close()
    rows = []
    for text in specs:
        policy = make_policy(text)
        policy.reset(seed)
        total, processing, inference = [], [], []
        for i in range(decisions):
            frame = frames_[i % len(frames_)]
            start = time.perf_counter()
            _, regions = background.regions(frame.rgb)
            mog = 1000 * (time.perf_counter() - start)
            decision = decide(policy, observe(frame, spec.camera, spec.reach_bounds, [r.mask for r in regions]))
            processing.append(mog + decision.processing_ms)
            inference.append(decision.inference_ms)
            total.append(processing[-1] + inference[-1])
        rows.append({"policy": text, **{f"{name}_{q}": float(np.percentile(values, p))
                                        for name, values in (("total", total), ("processing", processing),
                                                             ("inference", inference))
                                        for q, p in (("median", 50), ("p90", 90))}})
    return rows


def bench_s4g(config: str, scenes: int, workers: int, model: str | None, decisions: int) -> list[str]:
    """S4G's costs on this machine: label generation (scenes/min, labelled points/s, with
    `workers` processes, and what 1000 scenes would take), sampling and grouping at both
    presets, and with a model the decision time in its parts (S4G: 5,804 ms + 12.6 ms)."""
    import tempfile
    from dataclasses import replace

    import torch

    from selfsup_grasp.learners.s4g.net import PRESETS, cloud_indices
    from selfsup_grasp.pipeline.s4g_labels import LabelConfig, label_stats, run_labels

    lines = []
    if scenes:  # 0: decisions only
        label_config = replace(LabelConfig.load(config), scenes=scenes, workers=workers)
        with tempfile.TemporaryDirectory() as tmp:
            run = run_labels(label_config, Path(tmp) / "labels", progress=False)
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
        from selfsup_grasp.learners.s4g.policy import S4GPolicy
        from selfsup_grasp.pipeline.trials import observe, settle_scene
        from selfsup_grasp.policies.base import decide

        torch.set_num_threads(2)
        policy = S4GPolicy.from_model(model)
        spec = SceneSpec.load("random_test5")
        world = World(spec)
        parts: dict[str, list[float]] = {}
        totals = []
        for i in range(decisions):
            settled = settle_scene(world, 0, i % 5)
            world.discard(settled.state)
            decision = decide(policy, observe(settled.frame, spec.camera, spec.reach_bounds))
            totals.append((decision.processing_ms, decision.inference_ms))
            for k, v in policy.timings.items():
                parts.setdefault(k, []).append(v)
        world.close()
        processing, inference = np.median([t[0] for t in totals]), np.median([t[1] for t in totals])
        lines.append(f"decision ({policy.net.preset.name} preset, {torch.get_num_threads()} threads, {decisions} "
                     f"decisions on random_test5): processing {processing:.1f} ms + inference {inference:.1f} ms = "
                     f"{processing + inference:.1f} ms (medians; S4G: 5,804 + 12.6 ms on its GPU machine)")
        lines += [f"  {k}: {np.median(v):.1f} ms" for k, v in parts.items()]
    return lines
