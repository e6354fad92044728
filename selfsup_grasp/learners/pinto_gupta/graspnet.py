"""Pinto & Gupta's grasp net: AlexNet-shaped, 18 binary heads, one per 10-degree angle bin.

Five conv layers, fc6, fc7 and an 18-way output of independent sigmoids: output b is the
probability that a grasp at the patch centre with angle bin b succeeds. The rotation-equivariant
variant (`heads = "shared"`) has one output instead: the probability that a grasp closing along
the patch's horizontal succeeds; a grasp at angle theta is scored on the patch turned by -theta,
so every trial teaches the one head (the 18-head net's head b learns from 1/18 of them). Convolutions are
unpadded, so the fully-connected layers can be recast as convolutions (`dense_scores`) and the
net run over a whole image in one pass gives exactly the patch scores at stride-aligned centres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from selfsup_grasp.core.angles import ANGLE_BINS
from selfsup_grasp.learning import model_files


@dataclass(frozen=True)
class NetPreset:
    """Sizes of one preset of the same architecture."""

    name: str
    input_px: int
    conv: tuple[int, int, int, int, int]
    """Channels of conv1..conv5."""
    kernels: tuple[int, int, int, int, int]
    conv1_stride: int
    fc6: int
    fc7: int
    pool: tuple[bool, bool, bool, bool, bool]
    """Max-pool (3x3, stride 2) after each conv?"""
    dropout: float = 0.5
    """Dropout after fc6 and fc7 (AlexNet's 0.5; less for the narrow CPU net)."""


PRESETS = {
    # AlexNet as torchvision ships it (the one-tower variant), unpadded; 227 px as in the paper.
    "paper": NetPreset("paper", 227, (64, 192, 384, 256, 256), (11, 5, 3, 3, 3), 4, 4096, 1024,
                       (True, True, False, False, True)),
    # Same shape, sized so an epoch over 50K patches takes about two minutes on 2 CPU cores.
    "small": NetPreset("small", 48, (12, 24, 32, 32, 24), (5, 3, 3, 3, 3), 2, 128, 64,
                       (True, False, False, False, False), dropout=0.1),
    # Wider, for a CPU with time to spare: about 2 minutes an epoch over 50K patches here.
    "medium": NetPreset("medium", 64, (32, 64, 96, 96, 64), (5, 3, 3, 3, 3), 2, 512, 256,
                        (True, False, False, False, True), dropout=0.3),
}


CONV_CHUNK = 256
"""Patches convolved at a time when scoring: 1938 at once took 102 ms here, in runs of 64 to 1024
37 ms (a run's activations stay in cache), and a patch's features are the same bits in any batch
of two or more, so the chunks change nothing but the time."""

SHARED = "shared"
HEADS = ("18", SHARED)
"""The paper's 18 angle heads, or one head shared by all angles on turned patches."""


class GraspNet(nn.Module):
    """Patches (B x C x S x S, float in [0, 1]; C = 3 for RGB, 4 for RGB-D) -> 18 logits."""

    def __init__(self, preset: NetPreset | str = "small", outputs: int = ANGLE_BINS, channels: int = 3,
                 heads: str = "18"):
        super().__init__()
        if heads not in HEADS:
            raise ValueError(f"heads must be one of {', '.join(HEADS)}, got {heads!r}")
        self.preset = PRESETS[preset] if isinstance(preset, str) else preset
        self.channels, self.heads = channels, heads
        outputs = 1 if heads == SHARED else outputs
        p = self.preset
        layers, channels = [], self.channels
        for i, (out, k, pool) in enumerate(zip(p.conv, p.kernels, p.pool)):
            layers.append(nn.Conv2d(channels, out, k, stride=p.conv1_stride if i == 0 else 1))
            layers.append(nn.ReLU(inplace=True))
            if pool:
                layers.append(MaxPool3x3(3, 2))
            channels = out
        self.features = nn.Sequential(*layers)
        with torch.no_grad():
            shape = self.features(torch.zeros(1, self.channels, p.input_px, p.input_px)).shape
        self.feature_shape = tuple(shape[1:])
        self.fc6 = nn.Linear(shape[1] * shape[2] * shape[3], p.fc6)
        self.fc7 = nn.Linear(p.fc6, p.fc7)
        self.fc8 = nn.Linear(p.fc7, outputs)  # 18 angle heads (other counts: pretraining tasks)
        self.dropout = nn.Dropout(p.dropout)
        # Gaussian initialisation of the fc layers, as the paper; scaled to each layer's fan-in
        # (He), since the paper's fixed std 0.01 left our from-scratch net stuck at ln 2.
        for fc in (self.fc6, self.fc7, self.fc8):
            nn.init.normal_(fc.weight, std=(2.0 / fc.in_features) ** 0.5)
            nn.init.zeros_(fc.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.logits_of_normalised(_normalise(x))

    def logits_of_normalised(self, x: torch.Tensor) -> torch.Tensor:
        return self.logits_of_features(self.features(x).flatten(1))

    def logits_of_features(self, h: torch.Tensor) -> torch.Tensor:
        """The fc layers on flattened conv features (N x C*H*W)."""
        h = self.dropout(F.relu(self.fc6(h)))
        h = self.dropout(F.relu(self.fc7(h)))
        return self.fc8(h)

    def logits_of_pixels(self, pixels: np.ndarray, inverse: np.ndarray | None = None,
                         batch: int | None = None) -> torch.Tensor:
        """Logits of uint8 patches (N x S x S x C, as `perception.patches` crops them), or of
        `pixels[inverse]` (`perception.distinct_patches`' pair): bit for bit `forward` of those
        pixels / 255 laid out channels-last. A patch's conv features do not depend on the batch
        it is in (measured: oneDNN gives the same bits for any batch of two or more; a batch of
        one takes another path), its fc outputs do (the GEMM's blocking), so the convolutions run
        on the distinct patches and the fc layers, ~1 % of the time, on the batch asked for: all of
        it, or each `batch` rows of it in turn (several batches' patches cropped and convolved once)."""
        if inverse is None:
            return self.logits_of_features(self.features_of_pixels(pixels))
        rows_per_pass = batch or len(inverse)
        if rows_per_pass == 1:
            features = torch.cat([self.features_of_pixels(patch[None]) for patch in pixels])
        else:
            features = self.features_of_pixels(pixels if len(pixels) > 1 else np.concatenate([pixels, pixels]))
        rows = torch.from_numpy(inverse).split(rows_per_pass)
        return torch.cat([self.logits_of_features(features[part]) for part in rows])

    def features_of_pixels(self, pixels: np.ndarray) -> torch.Tensor:
        """Flattened conv features of uint8 patches (N x S x S x C), with one table lookup in place
        of four passes over the batch (conversion, scaling and `_normalise`'s two)."""
        n, size, _, channels = pixels.shape
        flat = np.ascontiguousarray(pixels).reshape(n * size, size * channels)
        x = torch.from_numpy(cv2.LUT(flat, NORMALISED_PIXELS)).view(n, size, size, channels).permute(0, 3, 1, 2)
        x = x.to(self.fc8.weight.device)
        if torch.is_grad_enabled() or n <= CONV_CHUNK:
            return self.features(x).flatten(1)
        return torch.cat([self.features(part).flatten(1) for part in x.tensor_split(math.ceil(n / CONV_CHUNK))])

    @property
    def stride(self) -> int:
        """Pixels of input between neighbouring outputs of `dense_scores`."""
        p = self.preset
        return p.conv1_stride * 2 ** sum(p.pool)

    def dense_scores(self, image: torch.Tensor) -> torch.Tensor:
        """Logits for every stride-aligned patch of an image (1 x 3 x H x W at the net's scale):
        the fc layers as convolutions. Returns 18 x H' x W'; output (i, j) is the patch whose
        top-left corner is input pixel (i * stride, j * stride)."""
        return self.dense_logits(image)[0]

    def dense_logits(self, images: torch.Tensor) -> torch.Tensor:
        """`dense_scores` of each of a batch of images (B x 3 x H x W): B x outputs x H' x W'."""
        return self.dense_logits_of_normalised(_normalise(images))

    def dense_logits_of_normalised(self, images: torch.Tensor) -> torch.Tensor:
        c, h, w = self.feature_shape
        features = self.features(images)
        x = F.conv2d(features, self.fc6.weight.view(-1, c, h, w), self.fc6.bias)
        x = F.conv2d(F.relu(x), self.fc7.weight[:, :, None, None], self.fc7.bias)
        return F.conv2d(F.relu(x), self.fc8.weight[:, :, None, None], self.fc8.bias)


def _normalise(x: torch.Tensor) -> torch.Tensor:
    """Pixels in [0, 1] to roughly zero mean, unit spread (per pixel, so dense mode agrees)."""
    return (x - 0.5) * 4.0


NORMALISED_PIXELS = _normalise(torch.arange(256, dtype=torch.uint8).float().div_(255.0)).numpy()
"""What `forward` makes of each uint8 value, as the same float32 operations make it."""


class MaxPool3x3(nn.MaxPool2d):
    """AlexNet's 3 x 3, stride 2 max-pool; without gradients, as the maxima of three strided
    views across then three down: the same values (a maximum is exact) in a third of the time
    of `max_pool2d`, which also finds indices nobody asks for. Training takes `max_pool2d`,
    whose gradient goes to one of tied inputs, not shared among them."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.requires_grad or (self.kernel_size, self.stride, self.padding, self.dilation) != (3, 2, 0, 1) \
                or self.ceil_mode:
            return super().forward(x)
        cols = (x.shape[-1] - 3) // 2 + 1
        x = torch.maximum(torch.maximum(x[..., 0:2 * cols - 1:2], x[..., 1:2 * cols:2]), x[..., 2:2 * cols + 1:2])
        rows = (x.shape[-2] - 3) // 2 + 1
        return torch.maximum(torch.maximum(x[..., 0:2 * rows - 1:2, :], x[..., 1:2 * rows:2, :]),
                             x[..., 2:2 * rows + 1:2, :])


def executed_head_loss(logits: torch.Tensor, angle_bins: torch.Tensor, labels: torch.Tensor,
                       weights: torch.Tensor | None = None) -> torch.Tensor:
    """Binary cross-entropy of the executed angle's head only: the other 17 get no gradient."""
    chosen = logits.gather(1, angle_bins.long().view(-1, 1)).squeeze(1)
    loss = F.binary_cross_entropy_with_logits(chosen, labels.float(), reduction="none")
    if weights is None:
        return loss.mean()
    return (loss * weights).sum() / weights.sum()


def load_alexnet_convs(net: GraspNet, path: str) -> int:
    """Copy conv weights from a local torchvision-format AlexNet state dict in a safetensors
    file (nothing is downloaded; torchvision's own `.pth` is a pickle: `convert-model` makes it
    data); returns the number of conv layers loaded. Needs the 'paper' preset's widths."""
    state = model_files.read_tensors(path, "AlexNet weights file")
    convs = [m for m in net.features if isinstance(m, nn.Conv2d)]
    keys = sorted({k.rsplit(".", 1)[0] for k in state if k.startswith("features.") and k.endswith("weight")},
                  key=lambda k: int(k.split(".")[1]))
    if len(keys) != len(convs):
        raise ValueError(f"{path}: expected {len(convs)} conv layers under 'features.', found {len(keys)}")
    for conv, key in zip(convs, keys):
        weight, bias = state[f"{key}.weight"], state[f"{key}.bias"]
        if weight.shape != conv.weight.shape:
            raise ValueError(f"{path}: {key}.weight has shape {tuple(weight.shape)}, the net's conv has "
                             f"{tuple(conv.weight.shape)} (use --preset paper for AlexNet weights)")
        with torch.no_grad():
            conv.weight.copy_(weight)
            conv.bias.copy_(bias)
    return len(convs)
