"""S4G's network: PointNet++ set abstraction and feature propagation to every point, with
per-point heads for the score class, the rotation (6-D, Gram-Schmidt) and the TCP offset.

Sampling and grouping run on the CPU outside the net (`cloud_indices`: farthest point
sampling by `fpsample`, neighbours and interpolation weights by `scipy.spatial.cKDTree`), so
the data loader computes them once per cloud; they depend only on distances, so a rotation
of the cloud about the vertical (the augmentation) leaves them valid.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn

from selfsup_grasp.learners.s4g.labels import SCORE_CLASSES, farthest_points


@dataclass(frozen=True)
class PointNetPreset:
    """Sizes of the net and its input (points, centroids per level, radii in m, neighbours)."""

    name: str
    points: int
    centroids: tuple[int, int, int]
    radii: tuple[float, float, float]
    neighbours: int
    sa_widths: tuple[tuple[int, ...], ...]
    fp_widths: tuple[tuple[int, ...], ...]
    head_width: int

    def as_dict(self) -> dict:
        return asdict(self)


PRESETS = {
    # S4G's released configuration: 25,600 points, 5120 / 1024 / 256 centroids, 64 neighbours.
    "paper": PointNetPreset("paper", 25600, (5120, 1024, 256), (0.02, 0.08, 0.32), 64,
                            ((64, 64, 128), (128, 128, 256), (256, 256, 512)), ((256, 256), (256, 128), (128, 128)),
                            128),
    # This 2-core CPU: a 320 x 240 view holds ~2,000 points of five objects.
    "small": PointNetPreset("small", 2048, (512, 128, 32), (0.02, 0.06, 0.2), 32,
                            ((32, 32, 64), (64, 64, 128), (128, 128, 256)), ((128, 128), (128, 64), (64, 64)), 64),
}


@dataclass
class CloudIndices:
    """Per level l = 1..3: centroid indices into level l-1 and their neighbours (n_l x k); per
    level l-1: its 3 nearest level-l centroids and inverse-distance weights."""

    centroids: list[np.ndarray]
    neighbours: list[np.ndarray]
    up_index: list[np.ndarray]
    up_weight: list[np.ndarray]


def cloud_indices(points: np.ndarray, preset: PointNetPreset) -> CloudIndices:
    """Farthest point sampling and radius-bounded k-nearest grouping for every level."""
    level = np.asarray(points, np.float32)
    centroids, neighbours, up_index, up_weight = [], [], [], []
    for count, radius in zip(preset.centroids, preset.radii):
        count = min(count, len(level))
        chosen = farthest_points(level, count)
        tree = cKDTree(level)
        centres = level[chosen]
        k = min(preset.neighbours, len(level))
        distance, index = tree.query(centres, k=k, distance_upper_bound=radius)
        index = np.asarray(index).reshape(len(centres), k)
        missing = ~np.isfinite(np.asarray(distance).reshape(len(centres), k))
        index[missing] = np.broadcast_to(index[:, :1], index.shape)[missing]  # pad with the nearest (itself)
        distance, nearest = cKDTree(centres).query(level, k=min(3, len(centres)))
        distance, nearest = np.asarray(distance).reshape(len(level), -1), np.asarray(nearest).reshape(len(level), -1)
        weight = 1.0 / np.maximum(distance, 1e-8)
        centroids.append(chosen.astype(np.int64))
        neighbours.append(index.astype(np.int64))
        up_index.append(nearest.astype(np.int64))
        up_weight.append((weight / weight.sum(axis=1, keepdims=True)).astype(np.float32))
        level = centres
    return CloudIndices(centroids, neighbours, up_index, up_weight)


def batch_indices(items: list[CloudIndices]) -> dict[str, list[torch.Tensor]]:
    return {name: [torch.from_numpy(np.stack([getattr(c, name)[lv] for c in items])) for lv in range(3)]
            for name in ("centroids", "neighbours", "up_index", "up_weight")}


def _gather(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """values B x N x C, index B x ... -> B x ... x C."""
    b = values.shape[0]
    flat = index.reshape(b, -1)
    out = torch.gather(values, 1, flat.unsqueeze(-1).expand(-1, -1, values.shape[-1]))
    return out.reshape(*index.shape, values.shape[-1])


def _mlp(widths: tuple[int, ...], inputs: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.Linear(inputs, width), nn.LayerNorm(width), nn.ReLU()]
        inputs = width
    return nn.Sequential(*layers)


class S4GNet(nn.Module):
    """PointNet++ (3 set abstraction levels, 3 feature propagation levels) with per-point heads."""

    def __init__(self, preset: str | PointNetPreset = "small"):
        super().__init__()
        self.preset = PRESETS[preset] if isinstance(preset, str) else preset
        p = self.preset
        channels, self.sa = 3, nn.ModuleList()
        skip = [3]
        for widths in p.sa_widths:
            self.sa.append(_mlp(widths, channels + 3))
            channels = widths[-1]
            skip.append(channels)
        self.fp = nn.ModuleList()
        for level, widths in zip((2, 1, 0), p.fp_widths):
            self.fp.append(_mlp(widths, channels + skip[level]))
            channels = widths[-1]
        self.score = nn.Sequential(_mlp((p.head_width,), channels), nn.Linear(p.head_width, SCORE_CLASSES))
        self.rotation = nn.Sequential(_mlp((p.head_width,), channels), nn.Linear(p.head_width, 6))
        self.offset = nn.Sequential(_mlp((p.head_width,), channels), nn.Linear(p.head_width, 3))

    def forward(self, xyz: torch.Tensor, idx: dict[str, list[torch.Tensor]]) -> dict[str, torch.Tensor]:
        """xyz B x N x 3 (m, table frame). Returns score logits B x N x 4, rotations B x N x 3 x 3,
        offsets B x N x 3 (m, TCP minus point)."""
        positions, features = [xyz], [xyz]
        for level, (mlp, radius) in enumerate(zip(self.sa, self.preset.radii)):
            here, feats = positions[-1], features[-1]
            centres = _gather(here, idx["centroids"][level])
            grouped = _gather(here, idx["neighbours"][level]) - centres.unsqueeze(2)
            grouped = torch.cat([grouped / radius, _gather(feats, idx["neighbours"][level])], dim=-1)
            features.append(mlp(grouped).max(dim=2).values)
            positions.append(centres)
        up = features[-1]
        for mlp, level in zip(self.fp, (2, 1, 0)):
            weights = idx["up_weight"][level].unsqueeze(-1)
            interpolated = (_gather(up, idx["up_index"][level]) * weights).sum(dim=2)
            up = mlp(torch.cat([interpolated, features[level]], dim=-1))
        return {"logits": self.score(up), "rotations": gram_schmidt(self.rotation(up)),
                "offsets": self.offset(up) * OFFSET_UNIT}


OFFSET_UNIT = 0.01
"""The offset head predicts centimetres; the translation loss is in them too (see `s4g_loss`)."""


def gram_schmidt(six: torch.Tensor) -> torch.Tensor:
    """6-D vectors (... x 6) to rotations (... x 3 x 3): b1 = N(a1), b2 = N(a2 - <a2, b1> b1), b3 = b1 x b2."""
    a1, a2 = six[..., :3], six[..., 3:]
    b1 = nn.functional.normalize(a1, dim=-1)
    b2 = nn.functional.normalize(a2 - (a2 * b1).sum(-1, keepdim=True) * b1, dim=-1)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-1)


CLASS_WEIGHTS = (0.5, 1.0, 1.0, 1.0)
"""Score cross-entropy weights (S4G: class 0 at 0.5)."""
LOSS_WEIGHTS = {"score": 1.0, "rotation": 5.0, "translation": 20.0}
"""S4G's loss weights."""


def s4g_loss(out: dict[str, torch.Tensor], classes: torch.Tensor, scores: torch.Tensor, rotations: torch.Tensor,
             offsets: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
    """1 x score cross-entropy on every point + on points with a feasible grasp 5 x rotation
    (squared Frobenius, the smaller over the gripper's two symmetric flips, weighted by the
    label score, as S4G's code) + 20 x translation (squared error, in cm)."""
    weight = torch.tensor(CLASS_WEIGHTS, dtype=out["logits"].dtype)
    score_loss = nn.functional.cross_entropy(out["logits"].reshape(-1, SCORE_CLASSES), classes.reshape(-1),
                                             weight=weight)
    positive = classes > 0
    if positive.any():
        pred, truth = out["rotations"][positive], rotations[positive]
        flipped = truth * torch.tensor([1.0, -1.0, -1.0])
        error = torch.minimum(((pred - truth) ** 2).sum((-1, -2)), ((pred - flipped) ** 2).sum((-1, -2)))
        w = scores[positive]
        rotation_loss = (error * w).sum() / w.sum().clamp_min(1e-6)
        translation_loss = (((out["offsets"][positive] - offsets[positive]) / OFFSET_UNIT) ** 2).sum(-1).mean()
    else:
        rotation_loss = translation_loss = out["logits"].sum() * 0
    total = (LOSS_WEIGHTS["score"] * score_loss + LOSS_WEIGHTS["rotation"] * rotation_loss
             + LOSS_WEIGHTS["translation"] * translation_loss)
    return total, {"score": score_loss.item(), "rotation": rotation_loss.item(),
                   "translation": translation_loss.item()}


def expected_score(logits: torch.Tensor) -> torch.Tensor:
    """The score a point's class distribution expects (class values 0, 1/3, 2/3, 1)."""
    from selfsup_grasp.learners.s4g.labels import CLASS_VALUES

    return torch.softmax(logits, dim=-1) @ torch.from_numpy(CLASS_VALUES)
