"""Grasp samples from trial stores: patches cut from the stored scene images on the fly.

A sample is (scene image, grasp pixel, angle, label, weight). Scene images stay decoded in
memory (about 230 KB each at 320 x 240) and every patch, augmented or not, comes from
`perception.patches.extract_patch`, the function the policies use too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from selfsup_grasp.core import seeding
from selfsup_grasp.core.angles import angle_bin
from selfsup_grasp.data.trial_store import DB_NAME, StoreError, TrialStore
from selfsup_grasp.perception.depth import NetInput, net_image
from selfsup_grasp.perception.patches import extract_patch, patch_size_px


@dataclass
class GraspSamples:
    """Samples in parallel arrays; `image` indexes `images`."""

    images: list[np.ndarray]
    masks: list[np.ndarray]
    """The MOG foreground mask of each image (for the heuristic baseline and pretraining)."""
    scene_keys: list[tuple[str, int]]
    """(store folder, scene index) of each image."""
    image: np.ndarray
    u: np.ndarray
    v: np.ndarray
    theta: np.ndarray
    label: np.ndarray
    weight: np.ndarray
    trial_key: np.ndarray
    """'folder:trial_id' of each sample, to match samples with test-set records."""
    patch_px: float

    def __len__(self) -> int:
        return len(self.u)

    def subset(self, index: np.ndarray) -> "GraspSamples":
        return GraspSamples(self.images, self.masks, self.scene_keys, self.image[index], self.u[index], self.v[index],
                            self.theta[index], self.label[index], self.weight[index], self.trial_key[index],
                            self.patch_px)

    @property
    def angle_bin(self) -> np.ndarray:
        return angle_bin(self.theta)


def load_samples(folders: list[str | Path], weights: list[float] | None = None, where: str = "valid = 1",
                 trial_ids: dict[str, set[int]] | None = None, net_input: NetInput = "rgb") -> GraspSamples:
    """Valid trials of campaign folders; `weights` scales each folder's samples (aggregation);
    `net_input` 'rgbd' adds the height channel to every image."""
    weights = weights or [1.0] * len(folders)
    images, masks, keys = [], [], []
    cols: dict[str, list] = {k: [] for k in ("image", "u", "v", "theta", "label", "weight", "trial_key")}
    patch_px = None
    for folder, w in zip(folders, weights):
        folder = Path(folder)
        with TrialStore.open(folder / DB_NAME, readonly=True) as store:
            t = store.trials(where)
            if trial_ids is not None:
                keep = np.isin(t["trial_id"], sorted(trial_ids.get(str(folder), set())))
                t = {k: v[keep] for k, v in t.items()}
            index_of = {}
            for k in np.unique(t["scene_index"]):
                scene = store.scene(int(k))
                size = patch_size_px(scene.intrinsics, scene.extrinsics)
                if patch_px is not None and abs(size - patch_px) > 0.5:
                    raise StoreError(f"{folder}: patch size {size:.1f} px differs from {patch_px:.1f} px of the "
                                     f"other data (another camera); patches would not be comparable")
                patch_px = size
                index_of[int(k)] = len(images)
                images.append(net_image(scene.rgb, scene.depth, scene.intrinsics, scene.extrinsics, net_input))
                masks.append(scene.roi_mask)
                keys.append((str(folder), int(k)))
        cols["image"].append(np.array([index_of[int(k)] for k in t["scene_index"]], dtype=np.int64))
        cols["u"].append(t["u"])
        cols["v"].append(t["v"])
        cols["theta"].append(t["theta"])
        cols["label"].append(t["success"].astype(np.float32))
        cols["weight"].append(np.full(len(t["u"]), w, np.float32))
        cols["trial_key"].append(np.array([f"{folder}:{i}" for i in t["trial_id"]], dtype=str))
    if patch_px is None:
        raise StoreError(f"no valid trials in {', '.join(map(str, folders))}")
    return GraspSamples(images, masks, keys, *(np.concatenate(cols[k]) for k in cols), patch_px=patch_px)


def split_by_scene(samples: GraspSamples, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of (train, validation) samples, whole scenes to one side: never split a scene."""
    rng = seeding.SPLIT.rng(seed)
    scenes = np.unique(samples.image)
    held = set(rng.choice(scenes, size=max(1, int(round(fraction * len(scenes)))), replace=False).tolist())
    in_val = np.isin(samples.image, sorted(held))
    return np.flatnonzero(~in_val), np.flatnonzero(in_val)


def balance_weights(samples: GraspSamples, index: np.ndarray) -> np.ndarray:
    """Per-sample weights (mean 1) giving successes and failures equal total weight."""
    w = samples.weight[index].astype(np.float64)
    pos = samples.label[index] > 0.5
    out = np.empty_like(w)
    for mask in (pos, ~pos):
        total = w[mask].sum()
        out[mask] = w[mask] * (0.5 * w.sum() / total if total > 0 else 0.0)
    return (out / out.mean()).astype(np.float32)


def make_batch(samples: GraspSamples, index: np.ndarray, out_px: int, rng: np.random.Generator | None = None,
               shared: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(patches B x C x S x S in [0, 1], angle bins, labels); with `rng`, each patch is rotated by
    a random angle and its grasp angle relabelled by the same turn. `shared` (the one-head net):
    each patch is turned by -theta so that its grasp closes along the horizontal (bin 0), and
    with `rng` by a further half turn at random (the same grasp, its fingers swapped)."""
    if shared:
        flips = np.pi * rng.integers(0, 2, len(index)) if rng is not None else np.zeros(len(index))
        turns = flips - samples.theta[index]
    else:
        turns = rng.uniform(0, 2 * np.pi, len(index)) if rng is not None else np.zeros(len(index))
    bins = np.zeros(len(index), np.int64) if shared else angle_bin(samples.theta[index] + turns)
    return patch_tensor(samples, index, out_px, turns), torch.as_tensor(bins), torch.from_numpy(samples.label[index])


def patch_tensor(samples: GraspSamples, index: np.ndarray, out_px: int, turns: np.ndarray) -> torch.Tensor:
    """The samples' patches, each turned counter-clockwise by its turn (rad), as the net reads them."""
    patches = np.stack([
        extract_patch(samples.images[samples.image[i]], samples.u[i], samples.v[i], samples.patch_px, out_px, a)
        for i, a in zip(index, turns)
    ])
    return torch.from_numpy(patches).permute(0, 3, 1, 2).float().div_(255.0)
