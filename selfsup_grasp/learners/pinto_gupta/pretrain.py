"""Our pretraining proxy: predict a patch's MOG foreground from its pixels.

The paper's conv layers came from ImageNet; nothing may be downloaded here, so the
pretraining ablation needs a task of our own on our own simulated images. We pick the MOG
foreground: its labels come free from every stored scene (the campaign's ROI masks, no grasp
labels), and telling object from table, with its outline, is what the grasp heads build on.
(Predicting a patch's rotation, the other candidate, is unlearnable here: seen from above,
a rotated object is as likely as the original.) The target is the foreground fraction in
each cell of a 4 x 4 grid over the patch; patches are rotated at random, masks alike.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from selfsup_grasp.data.trial_store import DB_NAME, TrialStore
from selfsup_grasp.learners.pinto_gupta import streams
from selfsup_grasp.learners.pinto_gupta.graspnet import GraspNet
from selfsup_grasp.learners.pinto_gupta.train import save_model
from selfsup_grasp.perception.patches import extract_patch, patch_size_px

GRID = 4


def pretrain(data: list[str], out: str, preset: str = "small", epochs: int = 5, per_scene: int = 20,
             batch_size: int = 128, lr: float = 1e-3, seed: int = 0, max_scenes: int = 2000) -> dict:
    """Train GraspNet's layers on the foreground task; writes `out/model.pt` for --init-from."""
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    rng = streams.PRETRAIN.rng(seed)
    images, masks, patch_px = [], [], None
    for folder in data:
        with TrialStore.open(Path(folder) / DB_NAME, readonly=True) as store:
            for k in store.scene_indices()[:max_scenes]:
                scene = store.scene(k)
                images.append(scene.rgb)
                masks.append(scene.roi_mask.astype(np.float32))
                patch_px = patch_size_px(scene.intrinsics, scene.extrinsics)
    # Centres: half on the foreground, half anywhere.
    centres = []
    for i, mask in enumerate(masks):
        rows, cols = np.nonzero(mask)
        h, w = mask.shape
        for j in range(per_scene):
            if j % 2 == 0 and len(rows):
                k = rng.integers(len(rows))
                centres.append((i, cols[k], rows[k]))
            else:
                centres.append((i, rng.uniform(0, w - 1), rng.uniform(0, h - 1)))
    centres = np.array(centres)
    net = GraspNet(preset, outputs=GRID * GRID)
    s = net.preset.input_px
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    Path(out).mkdir(parents=True, exist_ok=True)
    history = []
    for epoch in range(epochs):
        order = rng.permutation(len(centres))
        start, total = time.perf_counter(), 0.0
        net.train()
        for b in range(0, len(order), batch_size):
            pick = centres[order[b:b + batch_size]]
            turns = rng.uniform(0, 2 * np.pi, len(pick))
            x = np.stack([extract_patch(images[int(i)], u, v, patch_px, s, t) for (i, u, v), t in zip(pick, turns)])
            y = np.stack([cv2.resize(extract_patch(masks[int(i)], u, v, patch_px, s, t), (GRID, GRID),
                                     interpolation=cv2.INTER_AREA).ravel() for (i, u, v), t in zip(pick, turns)])
            logits = net(torch.from_numpy(x).permute(0, 3, 1, 2).float().div_(255.0))
            loss = F.binary_cross_entropy_with_logits(logits, torch.from_numpy(y))
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(pick)
        history.append({"epoch": epoch + 1, "loss": total / len(order), "seconds": time.perf_counter() - start})
        print(f"pretrain epoch {epoch + 1}: foreground BCE {history[-1]['loss']:.4f} "
              f"({len(order) / history[-1]['seconds']:.0f} patches/s)")
    save_model(net, Path(out) / "model.pt", patch_px, {"task": "mog-foreground", "trained_on": list(data)})
    (Path(out) / "log.json").write_text(json.dumps(history, indent=1))
    return history[-1]
