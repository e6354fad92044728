"""The candidate classifiers: a LeNet on GPD's projection images (3 or 12 channels) and a
PointNet on the points between the pads (PointNetGPD), with their model files."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from selfsup_grasp.core.arrays import distinct_rows
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.learners.gpd.candidates import IMAGE_PX
from selfsup_grasp.learning import model_files

Kind = Literal["gpd3", "gpd12", "pointnet"]
KINDS: tuple[str, ...] = ("gpd3", "gpd12", "pointnet")
OCCUPANCY_CHANNELS = (0, 4, 8)
"""The 3-channel images are the occupancy planes of the 12-channel ones."""


class LeNet(nn.Module):
    """GPD's classifier: two conv-pool stages and two fully connected layers."""

    def __init__(self, channels: int):
        super().__init__()
        self.features = nn.Sequential(nn.Conv2d(channels, 20, 5), nn.ReLU(), nn.MaxPool2d(2),
                                      nn.Conv2d(20, 50, 5), nn.ReLU(), nn.MaxPool2d(2))
        side = ((IMAGE_PX - 4) // 2 - 4) // 2
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(50 * side * side, 500), nn.ReLU(), nn.Linear(500, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x)).squeeze(-1)


class PointNet(nn.Module):
    """PointNetGPD's classifier: a shared point MLP, max pooling, a small head."""

    def __init__(self):
        super().__init__()
        self.points = nn.Sequential(nn.Linear(3, 64), nn.ReLU(), nn.Linear(64, 128), nn.ReLU(), nn.Linear(128, 256))
        self.head = nn.Sequential(nn.Linear(256, 128), nn.ReLU(), nn.Linear(128, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() or x.device.type != "cpu":
            return self.head(self.points(x).max(dim=1).values).squeeze(-1)
        return self.head(self._pooled_once_per_point(x)).squeeze(-1)

    def _pooled_once_per_point(self, x: torch.Tensor) -> torch.Tensor:
        """The max-pooled point features (N x 256 points -> N x 256), each distinct point of a
        candidate through the MLP once: a region of fewer than 256 points is drawn with
        replacement, and 61 % of the rows repeat in a clutter of five. The same bits as the
        whole batch: a row's outputs do not depend on the others in a batch of more than a few
        (measured), and a maximum is exact."""
        n, k, _ = x.shape
        rows = x.reshape(-1, 3).numpy()
        candidate = np.repeat(np.arange(n), k)
        first, _ = distinct_rows(np.c_[candidate, rows.view(np.int32)])
        if len(first) < 8:  # a handful of rows takes the GEMM's other path
            return self.points(x).max(dim=1).values
        features = self.points(torch.from_numpy(rows[first]))
        owner = torch.from_numpy(candidate[first])[:, None].expand_as(features)
        return torch.full((n, features.shape[1]), -torch.inf).scatter_reduce(0, owner, features, "amax")


def make_net(kind: str) -> nn.Module:
    if kind not in KINDS:
        raise ConfigError(f"classifier kind {kind!r} is not one of {', '.join(KINDS)}")
    return PointNet() if kind == "pointnet" else LeNet(3 if kind == "gpd3" else 12)


def save_classifier(net: nn.Module, kind: str, path: Path, extra: dict) -> None:
    model_files.write(path, {"kind": f"candidates:{kind}", "state": net.state_dict(), **extra})


def load_classifier(path: str | Path) -> tuple[nn.Module, str]:
    blob = model_files.read(path, "GPD-style classifier file")
    kind = str(blob.get("kind", ""))
    if not kind.startswith("candidates:"):
        raise ConfigError(f"{path}: not a GPD/PointNetGPD-style classifier (field 'kind' is {blob.get('kind')!r}, "
                          f"expected 'candidates:<{'|'.join(KINDS)}>')")
    if kind.split(":", 1)[1] not in KINDS:
        raise ConfigError(f"{path}: classifier kind {kind.split(':', 1)[1]!r} is not one of {', '.join(KINDS)}")
    model_files.require(blob, path, state=dict)
    net = make_net(kind.split(":", 1)[1])
    model_files.load_weights(net, blob["state"], path, f"the {kind.split(':', 1)[1]} classifier")
    net.eval()
    return net, kind.split(":", 1)[1]
