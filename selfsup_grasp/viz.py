"""Pictures people would rather look at than read: grasps on camera images, ROI masks,
contact sheets of trials."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from selfsup_grasp.core.geometry import project, top_down_matrix
from selfsup_grasp.core.gripper import BAXTER, GripperSpec

GREEN, RED, YELLOW = (40, 200, 40), (230, 40, 40), (250, 210, 40)


def pad_footprints(position: np.ndarray, rotation: np.ndarray, spec: GripperSpec = BAXTER) -> list[np.ndarray]:
    """World corners (4 x 3) of the two open pads' footprints around a grasp's TCP."""
    closing, normal = rotation[:, 1], rotation[:, 2]
    footprints = []
    for sign in (1.0, -1.0):
        inner = position + sign * closing * spec.open_width / 2
        outer = inner + sign * closing * spec.pad_thickness * 2
        half = normal * spec.finger_width / 2
        footprints.append(np.array([inner - half, inner + half, outer + half, outer - half]))
    return footprints


def draw_grasp(image: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray, position: np.ndarray,
               rotation: np.ndarray, colour: tuple[int, int, int], spec: GripperSpec = BAXTER,
               offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Draw a grasp in place on an RGB image: both open pads' footprints and the closing line.
    `offset` (px) is subtracted from projected points, for drawing on a crop."""
    def px(points: np.ndarray) -> np.ndarray:
        return np.round(project(points, intrinsics, world_from_camera) - offset).astype(np.int32)

    pads = [px(p) for p in pad_footprints(position, rotation, spec)]
    for pad in pads:
        cv2.fillPoly(image, [pad], colour)
    a, b = (tuple(int(c) for c in pad[:2].mean(axis=0)) for pad in pads)
    cv2.line(image, a, b, colour, 1, cv2.LINE_AA)
    cv2.circle(image, tuple(int(c) for c in px(position[None])[0]), 2, colour, -1, cv2.LINE_AA)
    return image


def crop(image: np.ndarray, u: float, v: float, size: int) -> np.ndarray:
    """A size x size crop centred on pixel (u, v), edge-padded where it leaves the image."""
    half = size // 2
    pad = [(half, half), (half, half)] + [(0, 0)] * (image.ndim - 2)
    padded = np.pad(image, pad, mode="edge")
    r, c = int(round(v)), int(round(u))
    return padded[r:r + size, c:c + size].copy()


def roi_picture(rgb: np.ndarray, mask: np.ndarray, boxes: Sequence[tuple[int, int, int, int]],
                chosen: int | None = None) -> np.ndarray:
    """Three panels: the image, the foreground mask, the image with each ROI's box."""
    mask_rgb = np.repeat((mask.astype(np.uint8) * 255)[..., None], 3, axis=2)
    boxed = rgb.copy()
    for i, (u, v, w, h) in enumerate(boxes):
        cv2.rectangle(boxed, (u, v), (u + w - 1, v + h - 1), YELLOW if i == chosen else GREEN, 1)
    return np.concatenate([rgb, mask_rgb, boxed], axis=1)


def trial_tile(rgb: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray, u: float, v: float,
               x: float, y: float, z: float, theta: float, success: bool, size: int, scale: int = 2) -> np.ndarray:
    """One trial: a patch around the grasp with the gripper's footprint, framed green
    (success) or red (failure)."""
    patch = crop(rgb, u, v, size)
    patch = cv2.resize(patch, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    colour = GREEN if success else RED
    # Draw in the upscaled crop's pixel frame: scale K and shift by the crop's origin.
    K = np.diag([scale, scale, 1.0]) @ np.asarray(intrinsics)
    origin = (scale * (round(u) - size // 2), scale * (round(v) - size // 2))
    draw_grasp(patch, K, world_from_camera, np.array([x, y, z]), top_down_matrix(theta), colour, offset=origin)
    cv2.rectangle(patch, (0, 0), (patch.shape[1] - 1, patch.shape[0] - 1), colour, 3)
    return patch


def grid(tiles: Sequence[np.ndarray], columns: int) -> np.ndarray:
    """Tiles of one size in rows of `columns`, blank-filled."""
    rows = math.ceil(len(tiles) / columns)
    h, w = tiles[0].shape[:2]
    sheet = np.full((rows * h, columns * w, 3), 255, np.uint8)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = tile
    return sheet


def save_rgb(path: str | Path, rgb: np.ndarray, scale: int = 1) -> Path:
    """Write an RGB image as PNG (nearest-neighbour upscaled by `scale`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if scale != 1:
        rgb = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return path
