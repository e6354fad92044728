"""Pinhole RGB-D cameras: intrinsics, extrinsics, metric depth and back-projection.

Frames: the camera frame is OpenCV's (x right, y down, z forward along the optical axis);
pixel (u, v) = (column, row) with integer coordinates at pixel centres. `world_from_camera`
is the 4x4 pose of the camera frame in the world frame (metres).
"""

from __future__ import annotations

import contextlib
import math
import os
import pkgutil
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pybullet as pb


@dataclass(frozen=True)
class CameraSpec:
    """A Kinect-like camera looking from `eye` at `target`."""

    width: int = 320
    """Image width (px)."""
    height: int = 240
    """Image height (px)."""
    fov_vertical: float = 43.0
    """Vertical field of view (degrees), as `computeProjectionMatrixFOV` takes it."""
    near: float = 0.3
    """Near clipping plane (m)."""
    far: float = 2.0
    """Far clipping plane (m)."""
    eye: tuple[float, float, float] = (0.0, 0.0, 0.7)
    """Camera position in the world (m)."""
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Point the optical axis passes through (m)."""
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    """World direction that appears as 'up' in the image."""
    depth_noise: float = 0.005
    """Standard deviation of multiplicative Gaussian depth noise (fraction of depth)."""
    rgb_noise: float = 2.0
    """Standard deviation of additive Gaussian RGB noise (intensity levels)."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera size must be positive, got {self.width}x{self.height}")
        if not 0 < self.near < self.far:
            raise ValueError(f"camera needs 0 < near < far, got near={self.near} far={self.far}")

    @property
    def intrinsics(self) -> np.ndarray:
        """3x3 pinhole matrix K (pixels)."""
        fy = (self.height / 2) / math.tan(math.radians(self.fov_vertical) / 2)
        return np.array([[fy, 0, (self.width - 1) / 2], [0, fy, (self.height - 1) / 2], [0, 0, 1]])

    @property
    def view_matrix(self) -> list[float]:
        return pb.computeViewMatrix(self.eye, self.target, self.up)

    @property
    def projection_matrix(self) -> list[float]:
        return pb.computeProjectionMatrixFOV(self.fov_vertical, self.width / self.height, self.near, self.far)

    @property
    def world_from_camera(self) -> np.ndarray:
        """4x4 extrinsics: the OpenCV camera frame's pose in the world."""
        gl_from_world = np.array(self.view_matrix).reshape(4, 4).T  # PyBullet is column-major
        cv_from_world = np.diag([1.0, -1.0, -1.0, 1.0]) @ gl_from_world  # GL looks along -z, y up
        return np.linalg.inv(cv_from_world)


@dataclass
class RGBD:
    """One camera frame: RGB (uint8 HxWx3), metric depth (float32 HxW, m), segmentation."""

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    """Body id per pixel (-1 = nothing): simulator truth, never an input to a learner."""


def depth_from_buffer(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer values in [0, 1] to metric depth along the optical axis (m)."""
    return (far * near / (far - (far - near) * buffer)).astype(np.float32)


def backproject(depth: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray,
                pixels: np.ndarray | None = None) -> np.ndarray:
    """World-frame points (N x 3, m) of the given (u, v) pixels, or of every pixel (H*W x 3)."""
    if pixels is None:
        v, u = np.indices(depth.shape)
        u, v, z = u.ravel(), v.ravel(), depth.ravel()
    else:
        pixels = np.asarray(pixels)
        u, v = pixels[:, 0], pixels[:, 1]
        z = depth[np.round(v).astype(int), np.round(u).astype(int)]
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    cam = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z, np.ones_like(z)], axis=0)
    return (world_from_camera @ cam)[:3].T


def project(points: np.ndarray, intrinsics: np.ndarray, world_from_camera: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N x 2, float) of world points (N x 3)."""
    points = np.atleast_2d(points)
    cam = np.linalg.inv(world_from_camera) @ np.c_[points, np.ones(len(points))].T
    uv = intrinsics @ cam[:3]
    return (uv[:2] / uv[2]).T


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level writes to stdout (file descriptor 1) for the duration."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class Renderer:
    """Renders camera frames in one client: EGL where it loads, else TinyRenderer.

    The choice is made once per client, so the empty-table background and every scene
    frame come from the same renderer (a mix breaks background subtraction).
    """

    def __init__(self, client: int, prefer_egl: bool = True):
        self.client = client
        self.plugin = -1
        self.name = "tiny"
        if prefer_egl:
            loader = pkgutil.get_loader("eglRenderer")
            if loader is not None:
                with quiet_stdout():  # the plugin prints GL driver details from C
                    plugin = pb.loadPlugin(loader.get_filename(), "_eglRendererPlugin", physicsClientId=client)
                if plugin >= 0:
                    self.name, self.plugin = "egl", plugin
        self._flag = pb.ER_BULLET_HARDWARE_OPENGL if self.name == "egl" else pb.ER_TINY_RENDERER

    def render(self, spec: CameraSpec, rng: np.random.Generator | None = None,
               view_matrix: list[float] | None = None) -> RGBD:
        """One frame; with `rng`, the spec's sensor noise is added (seeded, reproducible)."""
        projection = list(spec.projection_matrix)
        if self.name == "tiny":
            # TinyRenderer samples pixel corners, not centres: shift its image by half a pixel
            # so that both renderers agree with `intrinsics` (measured: 0.5 px in u and in v).
            projection[8] += 1.0 / spec.width
            projection[9] += 1.0 / spec.height
        _, _, rgba, buffer, seg = pb.getCameraImage(
            spec.width, spec.height, view_matrix or spec.view_matrix, projection,
            renderer=self._flag, shadow=0, physicsClientId=self.client,
        )
        rgb = np.asarray(rgba, np.uint8).reshape(spec.height, spec.width, 4)[..., :3]
        depth = depth_from_buffer(np.asarray(buffer, np.float32).reshape(spec.height, spec.width),
                                  spec.near, spec.far)
        seg = np.asarray(seg, np.int32).reshape(spec.height, spec.width)
        if rng is not None:
            if spec.rgb_noise > 0:
                noisy = rgb + rng.normal(0.0, spec.rgb_noise, rgb.shape)
                rgb = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
            if spec.depth_noise > 0:
                depth = (depth * (1 + rng.normal(0.0, spec.depth_noise, depth.shape))).astype(np.float32)
            depth = np.clip(depth, spec.near, spec.far)
        return RGBD(rgb=np.ascontiguousarray(rgb), depth=depth, segmentation=seg)
