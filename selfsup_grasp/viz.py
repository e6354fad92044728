"""Pictures people would rather look at than read: grasps drawn on camera images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from selfsup_grasp.sim.camera import CameraSpec, project
from selfsup_grasp.sim.gripper import BAXTER, GripperSpec

GREEN, RED, GREY = (40, 200, 40), (230, 40, 40), (150, 150, 150)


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


def draw_grasp(image: np.ndarray, camera: CameraSpec, position: np.ndarray, rotation: np.ndarray,
               colour: tuple[int, int, int], spec: GripperSpec = BAXTER) -> np.ndarray:
    """Draw a grasp in place on an RGB image: both pad footprints and the closing line."""
    K, pose = camera.intrinsics, camera.world_from_camera
    pads = [np.round(project(p, K, pose)).astype(np.int32) for p in pad_footprints(position, rotation, spec)]
    for pad in pads:
        cv2.fillPoly(image, [pad], colour)
    a, b = (pad[:2].mean(axis=0).astype(int) for pad in pads)
    cv2.line(image, tuple(map(int, a)), tuple(map(int, b)), colour, 1, cv2.LINE_AA)
    centre = np.round(project(position[None], K, pose)[0]).astype(int)
    cv2.circle(image, tuple(map(int, centre)), 2, colour, -1, cv2.LINE_AA)
    return image


def save_rgb(path: str | Path, rgb: np.ndarray, scale: int = 1) -> Path:
    """Write an RGB image as PNG (nearest-neighbour upscaled by `scale`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if scale != 1:
        rgb = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return path
