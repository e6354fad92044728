"""S4G's network: PointNet++ set abstraction and feature propagation to every point, with
per-point heads for the score class, the rotation (6-D, Gram-Schmidt) and where the grasp
centre (TCP) lies from the point.

Two grasp heads (`HEADS`). `anchored` places the TCP from the observed point in
the grasp's own frame: a class over back-off depths along the approach (S4G's released
formulation) and offsets along the closing line and across the pads, each bounded so that the
point always lies between the pads of its own grasp; a rotation error turns the grasp about
its point instead of carrying the centre off it. `free` (the default) regresses the TCP minus
the point in the table's frame. Measured side by side (issue 47), the two learn the same: what
is left of the centre error is the labels' own spread about the point.

Sampling and grouping run on the CPU outside the net (`cloud_indices`: farthest point
sampling by `fpsample`, neighbours and interpolation weights by `scipy.spatial.cKDTree`), so
the data loader computes them once per cloud; they depend only on distances, so a rotation
of the cloud about the vertical (the augmentation) leaves them valid.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn

from selfsup_grasp.core.geometry import voxel_keys
from selfsup_grasp.core.gripper import BAXTER
from selfsup_grasp.learners.s4g.labels import SCORE_CLASSES, farthest_points
from selfsup_grasp.learners.s4g.settings import HEADS


@dataclass(frozen=True)
class PointNetPreset:
    """Sizes of the net and its input (points, centroids per level, radii in m, neighbours), and
    the voxel the view cloud is averaged on first, so that a level's reach is its radius
    whatever the scene's point density."""

    name: str
    points: int
    centroids: tuple[int, int, int]
    radii: tuple[float, float, float]
    neighbours: int
    sa_widths: tuple[tuple[int, ...], ...]
    fp_widths: tuple[tuple[int, ...], ...]
    head_width: int
    voxel: float
    normals: bool = False
    """Also give the net each point's surface normal (from its neighbours in the view)."""

    def as_dict(self) -> dict:
        return asdict(self)


PRESETS = {
    # S4G's released configuration: 25,600 points, 5120 / 1024 / 256 centroids, 64 neighbours.
    "paper": PointNetPreset("paper", 25600, (5120, 1024, 256), (0.02, 0.08, 0.32), 64,
                            ((64, 64, 128), (128, 128, 256), (256, 256, 512)), ((256, 256), (256, 128), (128, 128)),
                            128, 0.002),
    # This 2-core CPU: at 4 mm a 320 x 240 view holds ~1,100 voxels of five objects, ~2,200 of ten.
    "small": PointNetPreset("small", 2048, (512, 128, 32), (0.02, 0.06, 0.2), 32,
                            ((32, 32, 64), (64, 64, 128), (128, 128, 256)), ((128, 128), (128, 64), (64, 64)), 64,
                            0.004),
}
# The same net, told the view's surface normals: the orientation of an edge without learning it
# from coordinates alone.
PRESETS["small-normals"] = replace(PRESETS["small"], name="small-normals", normals=True)


def view_normals(points: np.ndarray, radius: float = 0.01, viewpoint: np.ndarray | None = None,
                 most: int = 64) -> np.ndarray:
    """Unit normals of a view cloud (N x 3): the least principal axis of the points within
    `radius` of each (up to `most`), turned towards `viewpoint` (the camera's position), or up
    without one; (0, 0, 1) where fewer than 3 points are that near."""
    points = np.asarray(points, np.float64)
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    if len(points) < 3:
        return normals.astype(np.float32)
    distance, near = cKDTree(points).query(points, k=min(most, len(points)), distance_upper_bound=radius)
    inside = np.isfinite(distance)
    near = np.where(inside, near, 0)
    count = inside.sum(axis=1, keepdims=True)
    mean = np.einsum("nk,nkj->nj", inside, points[near]) / count
    local = (points[near] - mean[:, None]) * inside[..., None]
    fitted = count[:, 0] >= 3
    normals[fitted] = np.linalg.eigh(np.einsum("nki,nkj->nij", local[fitted], local[fitted]))[1][:, :, 0]
    towards = np.array([0.0, 0.0, 1.0]) if viewpoint is None else np.asarray(viewpoint) - points
    normals[np.einsum("nj,nj->n", normals, np.broadcast_to(towards, normals.shape)) < 0] *= -1
    return normals.astype(np.float32)


@dataclass
class VoxelCloud:
    """A view cloud averaged on a voxel grid: one point per occupied voxel (its mean, steadier
    than any one depth pixel), and for each the viewed point nearest that mean (which carries
    the voxel's label)."""

    points: np.ndarray
    source: np.ndarray


def voxel_cloud(points: np.ndarray, voxel: float) -> VoxelCloud:
    """Duplicates and density gone: the mean of the points in each `voxel`-sized cell."""
    points = np.asarray(points, np.float64)
    if len(points) == 0:
        return VoxelCloud(np.zeros((0, 3), np.float32), np.zeros(0, np.int64))
    _, cell, counts = np.unique(voxel_keys(points, voxel), return_inverse=True, return_counts=True)
    # sums in point order, as np.add.at adds them
    means = np.stack([np.bincount(cell, weights=points[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    means /= counts[:, None]
    distance = np.linalg.norm(points - means[cell], axis=1)
    order = np.lexsort((distance, cell))
    first = np.r_[0, np.flatnonzero(np.diff(cell[order])) + 1]
    return VoxelCloud(means.astype(np.float32), order[first].astype(np.int64))


def input_rows(count: int, preset: PointNetPreset, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """Which of `count` voxel points fill the net's `preset.points` rows, and how many of the
    rows are distinct: a random subset where there are more, every point and then repeats
    (which change no feature, see `cloud_indices`) where there are fewer."""
    if count >= preset.points:
        return np.sort(rng.choice(count, preset.points, replace=False)), preset.points
    return np.resize(np.arange(count), preset.points), count


@dataclass
class CloudIndices:
    """Per level l = 1..3: centroid indices into level l-1 and their neighbours (n_l x k); per
    level l-1: its 3 nearest level-l centroids and inverse-distance weights."""

    centroids: list[np.ndarray]
    neighbours: list[np.ndarray]
    up_index: list[np.ndarray]
    up_weight: list[np.ndarray]


def cloud_indices(points: np.ndarray, preset: PointNetPreset, distinct: int | None = None) -> CloudIndices:
    """Farthest point sampling, ball grouping (up to `neighbours` points within the radius) and
    interpolation weights for every level, over the first `distinct` rows only: rows after them
    repeat earlier ones, so a group never holds a copy and its reach is the radius, however many
    times the cloud was repeated to fill the net's rows."""
    level = np.asarray(points, np.float32)
    distinct = len(level) if distinct is None else int(distinct)
    if not 0 < distinct <= len(level):
        raise ValueError(f"cloud_indices: {distinct} distinct rows of a {len(level)}-point cloud")
    centroids, neighbours, up_index, up_weight = [], [], [], []
    for count, radius in zip(preset.centroids, preset.radii):
        count = min(count, len(level))
        unique = level[:distinct]
        chosen = farthest_points(unique, min(count, distinct))
        distinct_centres = len(chosen)
        chosen = np.resize(chosen, count)
        centres = level[chosen]
        k = min(preset.neighbours, distinct)
        distance, index = cKDTree(unique).query(centres, k=k, distance_upper_bound=radius)
        index = np.asarray(index).reshape(count, k)
        missing = ~np.isfinite(np.asarray(distance).reshape(count, k))
        index[missing] = np.broadcast_to(index[:, :1], index.shape)[missing]  # pad with the nearest (itself)
        index = np.pad(index, ((0, 0), (0, preset.neighbours - k)), mode="edge")
        up = min(3, distinct_centres)
        distance, nearest = cKDTree(centres[:distinct_centres]).query(level, k=up)
        distance, nearest = np.asarray(distance).reshape(len(level), up), np.asarray(nearest).reshape(len(level), up)
        weight = 1.0 / np.maximum(distance, 1e-8)
        weight = np.pad(weight / weight.sum(axis=1, keepdims=True), ((0, 0), (0, 3 - up)))
        centroids.append(chosen.astype(np.int64))
        neighbours.append(index.astype(np.int64))
        up_index.append(np.pad(nearest, ((0, 0), (0, 3 - up)), mode="edge").astype(np.int64))
        up_weight.append(weight.astype(np.float32))
        level, distinct = centres, distinct_centres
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


DEPTH_BINS = np.arange(-20.0, 20.0, 4.0) / 1000 + 0.002
"""Centres (m) of the anchored head's depth classes: the TCP this far along the approach from
the point, in 4 mm steps over [-20, 20] mm (the labels' 5-95 % span is -12 to +9 mm)."""

ANCHOR_BOUNDS = (BAXTER.open_width / 2, BAXTER.finger_width / 2)
"""The anchored head's offsets along the closing line and across the pads (m) are bounded by
half the open gripper's width and half the pads' width: the point stays between the pads."""


def depth_class(along: torch.Tensor) -> torch.Tensor:
    """The depth class of TCP offsets along the approach (m): the nearest bin centre."""
    edges = torch.as_tensor((DEPTH_BINS[1:] + DEPTH_BINS[:-1]) / 2, dtype=along.dtype, device=along.device)
    return torch.bucketize(along.contiguous(), edges)


class S4GNet(nn.Module):
    """PointNet++ (3 set abstraction levels, 3 feature propagation levels) with per-point heads."""

    def __init__(self, preset: str | PointNetPreset = "small", head: str = "free"):
        super().__init__()
        if head not in HEADS:
            raise ValueError(f"head must be one of {', '.join(HEADS)}, got {head!r}")
        self.head = head
        self.preset = PRESETS[preset] if isinstance(preset, str) else preset
        p = self.preset
        inputs = 6 if p.normals else 3
        channels, self.sa = inputs, nn.ModuleList()
        skip = [inputs]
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
        if head == "free":
            self.offset = nn.Sequential(_mlp((p.head_width,), channels), nn.Linear(p.head_width, 3))
        else:  # depth classes and the offsets along the closing line and across the pads, in the grasp's frame
            self.anchor = nn.Sequential(_mlp((p.head_width,), channels), nn.Linear(p.head_width, len(DEPTH_BINS) + 2))

    def forward(self, xyz: torch.Tensor, idx: dict[str, list[torch.Tensor]],
                normals: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """xyz B x N x 3 (m, table frame). Returns score logits B x N x 4, rotations B x N x 3 x 3,
        offsets B x N x 3 (m, TCP minus point); the anchored head also its depth logits
        (B x N x len(DEPTH_BINS)) and its offsets along the closing line and across the pads
        (`across`, B x N x 2, m), from which `offsets` follow (at the most likely depth)."""
        if self.preset.normals and normals is None:
            raise ValueError(f"preset {self.preset.name!r} needs the points' normals")
        positions, features = [xyz], [torch.cat([xyz, normals], dim=-1) if self.preset.normals else xyz]
        for level in range(len(self.sa)):
            centres = _gather(positions[-1], idx["centroids"][level])
            features.append(self.set_abstraction(level, positions[-1], features[-1], centres,
                                                 idx["neighbours"][level]))
            positions.append(centres)
        up = features[-1]
        for mlp, level in zip(self.fp, (2, 1, 0)):
            weights = idx["up_weight"][level].unsqueeze(-1)
            interpolated = (_gather(up, idx["up_index"][level]) * weights).sum(dim=2)
            up = mlp(torch.cat([interpolated, features[level]], dim=-1))
        # the heads' outputs in float32 also where the trunk ran in bfloat16 (`s4g train --precision`)
        out = {"logits": self.score(up).float(), "rotations": gram_schmidt(self.rotation(up).float())}
        if self.head == "free":
            out["offsets"] = self.offset(up).float() * OFFSET_UNIT
            return out
        anchor = self.anchor(up).float()
        bounds = torch.as_tensor(ANCHOR_BOUNDS, dtype=xyz.dtype, device=xyz.device)
        out["depth_logits"], out["across"] = anchor[..., :-2], bounds * torch.tanh(anchor[..., -2:])
        along = torch.as_tensor(DEPTH_BINS, dtype=xyz.dtype, device=xyz.device)[out["depth_logits"].argmax(-1)]
        out["offsets"] = anchored_offsets(out["rotations"], along, out["across"])
        return out

    def set_abstraction(self, level: int, points: torch.Tensor, features: torch.Tensor, centres: torch.Tensor,
                        neighbours: torch.Tensor) -> torch.Tensor:
        """A level's feature per centre: its MLP over each neighbour's [(p - c) / r, f(p)], max-pooled.
        The first layer of those rows is W_x p / r + W_f f(p) - W_x c / r + b: its point part is
        computed once per point and gathered, not once per group the point is in."""
        mlp, radius = self.sa[level], self.preset.radii[level]
        first = mlp[0]
        reach = first.weight[:, :3].T / radius
        per_point = points @ reach + features @ first.weight[:, 3:].T
        grouped = _gather(per_point, neighbours) - (centres @ reach - first.bias).unsqueeze(2)
        return mlp[1:](grouped).max(dim=2).values


def anchored_offsets(rotations: torch.Tensor, along: torch.Tensor, across: torch.Tensor) -> torch.Tensor:
    """TCP minus point (... x 3) of grasps `along` their approach (...) and `across` (... x 2:
    along the closing line, across the pads) from the point, m: the anchored head's centre."""
    return torch.einsum("...ij,...j->...i", rotations, torch.cat([along.unsqueeze(-1), across], dim=-1))


OFFSET_UNIT = 0.01
"""The offset head predicts centimetres; the translation loss is in them too (see `s4g_loss`)."""


def gram_schmidt(six: torch.Tensor) -> torch.Tensor:
    """6-D vectors (... x 6) to rotations (... x 3 x 3): b1 = N(a1), b2 = N(a2 - <a2, b1> b1), b3 = b1 x b2."""
    a1, a2 = six[..., :3], six[..., 3:]
    b1 = nn.functional.normalize(a1, dim=-1)
    b2 = nn.functional.normalize(a2 - (a2 * b1).sum(-1, keepdim=True) * b1, dim=-1)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-1)


LOSS_WEIGHTS = {"feasible": 1.0, "class": 0.5, "rotation": 1.0, "translation": 0.5, "depth": 0.5}
"""Weights of the loss terms. S4G's (1 x score, 5 x rotation, 20 x translation in its units)
left 80% of the loss to translation and under 2% to the score, whose head then hardly trained;
these give each term a share of the same order (`s4g train` prints the shares per epoch). The
anchored head's translation is its two offsets (squared, cm), its depth a cross-entropy."""


def feasible_logit(logits: torch.Tensor) -> torch.Tensor:
    """log P(feasible) / P(not): any score class against class 0."""
    return torch.logsumexp(logits[..., 1:], dim=-1) - logits[..., 0]


def s4g_loss(out: dict[str, torch.Tensor], classes: torch.Tensor, scores: torch.Tensor, rotations: torch.Tensor,
             offsets: torch.Tensor, real: torch.Tensor | None = None,
             weights: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """Over the real (not repeated) points: balanced binary cross-entropy of feasibility (the
    positives and the negatives weigh half each), the score class's cross-entropy on positives,
    and on positives the rotation (squared Frobenius, the smaller over the gripper's two
    symmetric flips, weighted by the label score, as S4G) and the centre: the free head's
    translation (squared error, cm), or the anchored head's offsets along the closing line and
    across the pads (squared error, cm, in the flip nearest the prediction) and its depth class
    (cross-entropy).
    `rotations` B x N x 3 x 3 and `offsets` B x N x 3, or B x N x K x ... with each point's K
    choices: the rotation and centre terms then take the choice nearest the prediction.
    `weights` (per point, optional) scale each point's feasibility term (Gamma for a hard
    negative); a point of weight 0 is one no label speaks for and is left out of every term."""
    anchored = "depth_logits" in out
    terms = ("class", "rotation", "translation") + (("depth",) if anchored else ())
    real = torch.ones_like(classes, dtype=torch.bool) if real is None else real
    if weights is not None:
        real = real & (weights > 0)
        if not real.any():
            zero = out["logits"].sum() * 0
            return zero, {k: 0.0 for k in ("feasible",) + terms}
    logits, classes = out["logits"][real], classes[real]
    target = (classes > 0).to(logits.dtype)
    share = target.mean().clamp(1e-3, 1 - 1e-3)
    weight = torch.where(target > 0, 0.5 / share, 0.5 / (1 - share))
    if weights is not None:
        w = weights[real].to(logits.dtype)
        weight = weight * w / w.mean()
    bce = nn.functional.binary_cross_entropy_with_logits(feasible_logit(logits), target, reduction="none")
    parts = {"feasible": (bce * weight).mean()}
    positive = classes > 0
    if positive.any():
        parts["class"] = nn.functional.cross_entropy(logits[positive][:, 1:], classes[positive] - 1)
        truth, shift = rotations[real][positive], offsets[real][positive]
        if truth.dim() == 3:  # one choice per point
            truth, shift = truth.unsqueeze(1), shift.unsqueeze(1)
        pred = out["rotations"][real][positive].unsqueeze(1)
        flipped = truth * truth.new_tensor([1.0, -1.0, -1.0])
        straight = ((pred - truth) ** 2).sum((-1, -2))
        error = torch.minimum(straight, ((pred - flipped) ** 2).sum((-1, -2)))
        if anchored:  # the label's centre in its own frame, flipped to the predicted rotation's side
            local = torch.einsum("pkji,pkj->pki", truth, shift)
            sign = torch.where(straight <= error, 1.0, -1.0).unsqueeze(-1)
            along, across = local[..., 0], local[..., 1:] * sign
            moved = (((out["across"][real][positive].unsqueeze(1) - across) / OFFSET_UNIT) ** 2).sum(-1)
        else:
            moved = (((out["offsets"][real][positive].unsqueeze(1) - shift) / OFFSET_UNIT) ** 2).sum(-1)
        nearest = (LOSS_WEIGHTS["rotation"] * error + LOSS_WEIGHTS["translation"] * moved).argmin(1, keepdim=True)
        error, moved = error.gather(1, nearest)[:, 0], moved.gather(1, nearest)[:, 0]
        w = scores[real][positive]
        parts["rotation"] = (error * w).sum() / w.sum().clamp_min(1e-6)
        parts["translation"] = moved.mean()
        if anchored:
            depth = depth_class(along.gather(1, nearest)[:, 0])
            parts["depth"] = nn.functional.cross_entropy(out["depth_logits"][real][positive], depth)
    else:
        parts.update({k: logits.sum() * 0 for k in terms})
    total = sum(LOSS_WEIGHTS[k] * v for k, v in parts.items())
    return total, {k: LOSS_WEIGHTS[k] * v.item() for k, v in parts.items()}


def expected_score(logits: torch.Tensor) -> torch.Tensor:
    """The score a point's class distribution expects (class values 0, 1/3, 2/3, 1): P(feasible)
    times the expected score class given feasible."""
    from selfsup_grasp.learners.s4g.labels import CLASS_VALUES

    return torch.softmax(logits, dim=-1) @ torch.from_numpy(CLASS_VALUES).to(logits.device)
