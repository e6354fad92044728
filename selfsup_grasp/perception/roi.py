"""Region of interest by background subtraction (OpenCV MOG2), as in the paper (section 3.A).

The background model learns the empty table from noisy frames; each scene image is then
split into foreground regions, and a trial picks one at random so as not to waste trials
on empty table. No simulator state is used: only the RGB images.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class RoiSettings:
    """MOG2 and clean-up parameters (the `[roi]` table of a campaign)."""

    history: int = 50
    var_threshold: float = 16.0
    """Squared Mahalanobis distance for a pixel to count as foreground."""
    background_frames: int = 30
    """Noisy empty-table frames the background model learns from."""
    opening: int = 3
    """Side (px) of the square kernel of the morphological opening; 0 turns it off."""
    min_area: int = 20
    """Smallest foreground region (px) kept as a candidate ROI."""

    def __post_init__(self) -> None:
        if self.history <= 0 or self.background_frames <= 0 or self.var_threshold <= 0:
            raise ValueError("roi history, background_frames and var_threshold must be > 0")
        if self.opening < 0 or self.min_area < 1:
            raise ValueError(f"roi opening must be >= 0 and min_area >= 1, got {self.opening}, {self.min_area}")


@dataclass
class Region:
    """One connected foreground region."""

    mask: np.ndarray
    """Boolean H x W mask of the region's pixels."""
    box: tuple[int, int, int, int]
    """(u0, v0, width, height) in pixels."""
    area: int


class BackgroundModel:
    """A MOG2 model of the empty table; `foreground` never updates it (learning rate 0)."""

    def __init__(self, settings: RoiSettings, empty_frames: list[np.ndarray]):
        self.settings = settings
        self.mog = cv2.createBackgroundSubtractorMOG2(history=settings.history,
                                                      varThreshold=settings.var_threshold, detectShadows=False)
        for frame in empty_frames:
            self.mog.apply(frame, learningRate=-1)

    def foreground(self, rgb: np.ndarray) -> np.ndarray:
        """Boolean foreground mask of an image, cleaned by a morphological opening."""
        mask = self.mog.apply(rgb, learningRate=0)
        k = self.settings.opening
        if k > 0:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
        return mask > 0

    def regions(self, rgb: np.ndarray) -> tuple[np.ndarray, list[Region]]:
        """The foreground mask and its connected regions of at least `min_area` pixels."""
        mask = self.foreground(rgb)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        regions = [Region(labels == i, tuple(int(v) for v in stats[i, :4]), int(stats[i, 4]))
                   for i in range(1, count) if stats[i, 4] >= self.settings.min_area]
        return mask, regions


def union(regions: list[Region], shape: tuple[int, int]) -> np.ndarray:
    """All regions' pixels as one boolean mask."""
    mask = np.zeros(shape, bool)
    for region in regions:
        mask |= region.mask
    return mask


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0
