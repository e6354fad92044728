"""Rendering RGB-D frames in PyBullet from the cameras of `core.geometry`."""

from __future__ import annotations

import pkgutil
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from selfsup_grasp.core.geometry import CameraSpec, depth_from_buffer
from selfsup_grasp.sim import quiet_stdout


@dataclass
class RGBD:
    """One camera frame: RGB (uint8 HxWx3), metric depth (float32 HxW, m), segmentation."""

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    """Body id per pixel (-1 = nothing): simulator truth, never an input to a learner."""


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
        projection = list(pb.computeProjectionMatrixFOV(spec.fov_vertical, spec.width / spec.height,
                                                        spec.near, spec.far))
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
        frame = RGBD(rgb=np.ascontiguousarray(rgb), depth=depth, segmentation=seg)
        return frame if rng is None else with_sensor_noise(frame, spec, rng)


def with_sensor_noise(frame: RGBD, spec: CameraSpec, rng: np.random.Generator) -> RGBD:
    """`frame` as the sensor of `spec` sees it: seeded RGB and depth noise (a render with `rng`
    is this of the clean render, so many noisy views of one still scene need one render)."""
    rgb, depth = frame.rgb, frame.depth
    if spec.rgb_noise > 0:
        noisy = rgb + rng.normal(0.0, spec.rgb_noise, rgb.shape)
        rgb = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    if spec.depth_noise > 0:
        depth = (depth * (1 + rng.normal(0.0, spec.depth_noise, depth.shape))).astype(np.float32)
    depth = np.clip(depth, spec.near, spec.far)
    return RGBD(rgb=np.ascontiguousarray(rgb), depth=depth, segmentation=frame.segmentation)
