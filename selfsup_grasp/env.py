"""The Gymnasium tabletop grasping env: one step is one lift-labelled grasp attempt.

Randomised on reset (from `np_random` only): which objects, their sizes, drop poses and
colours (per the scene spec), and the camera's sensor noise. Success: the gripper's own
sensing after the lift (`GripperReading.holding`). Units: metres and radians, world frame
with the table top at z = 0. An episode is clutter removal: every object the gripper holds
is taken off the table, and the episode ends when the table is clear (terminated) or after
`max_attempts` attempts (truncated). The action space is the scene's reach (`SceneSpec.reach`),
which may be wider than the area objects are dropped in; `info` counts the objects that fell
off the table and those left outside the reach.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from selfsup_grasp.core.config import ConfigError, from_dict
from selfsup_grasp.core.geometry import matrix_from_rotvec, project
from selfsup_grasp.core.grasps import GraspAction, PlanarGrasp, PoseGrasp
from selfsup_grasp.sim.camera import RGBD
from selfsup_grasp.sim.grasp import GraspOutcome, execute_action
from selfsup_grasp.sim.objects import ObjectSpec
from selfsup_grasp.sim.scene import SceneSpec, World
from selfsup_grasp.viz import GREEN, RED, draw_grasp

DEFAULT_SCENE = "random_train5"
MAX_GRASP_HEIGHT = 0.3
"""Highest TCP z (m) an SE(3) action may ask for."""


def parse_objects(objects: Any) -> list[ObjectSpec]:
    """An exact object list (dicts as in the scene docs, or `ObjectSpec`s), validated."""
    if not isinstance(objects, (list, tuple)):
        raise ConfigError(f"options['objects']: expected a list of objects, got {objects!r}")
    return [o if isinstance(o, ObjectSpec) else from_dict(ObjectSpec, o, f"options['objects'][{i}]")
            for i, o in enumerate(objects)]


class TabletopGraspEnv(gym.Env):
    """Planar grasps (x, y, theta) at the head camera's RGB-D view of a tabletop."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, scene: str | Path | SceneSpec = DEFAULT_SCENE, render_mode: str | None = None,
                 max_attempts: int | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.scene_spec = scene if isinstance(scene, SceneSpec) else SceneSpec.load(scene)
        self.render_mode = render_mode
        self.max_attempts = max_attempts or self.scene_spec.max_attempts
        self.world = World(self.scene_spec)
        cam = self.scene_spec.camera
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8),
            "depth": spaces.Box(0.0, cam.far, (cam.height, cam.width), np.float32),
        })
        self.action_space = self._make_action_space()
        self._frame: RGBD | None = None
        self._last: GraspOutcome | None = None
        self._attempts = 0
        self._fallen = 0

    # --- actions ----------------------------------------------------------------------------
    def _make_action_space(self) -> spaces.Box:
        (x0, x1), (y0, y1) = self.scene_spec.reach_bounds
        return spaces.Box(np.array([x0, y0, 0.0], np.float32), np.array([x1, y1, math.pi], np.float32),
                          dtype=np.float32)

    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        low, high = self.action_space.low - 1e-6, self.action_space.high + 1e-6
        if np.any(a < low) or np.any(a > high):
            raise ValueError(f"action {a.tolist()} is outside the action space "
                             f"[{self.action_space.low.tolist()}, {self.action_space.high.tolist()}]")
        return a

    def grasp_action(self, action: np.ndarray) -> GraspAction:
        """The grasp an action array asks for (planar: the executor takes its height from depth)."""
        x, y, theta = (float(v) for v in action)
        u, v = project(np.array([[x, y, 0.0]]), self.scene_spec.camera.intrinsics,
                       self.scene_spec.camera.world_from_camera)[0]
        return PlanarGrasp(float(u), float(v), x, y, theta % math.pi)

    # --- gym API ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"objects"}
        if unknown:
            raise ValueError(f"unknown reset option {sorted(unknown)[0]!r} (known: 'objects')")
        if "objects" in options:
            self.world.load_objects(parse_objects(options["objects"]))
        else:
            self.world.sample_scene(self.np_random)
        self._attempts, self._last, self._fallen = 0, None, 0
        self._frame = self.world.render(self.np_random)
        return self._observation(), self._info()

    def step(self, action):
        """Gymnasium's form of `attempt`: an action array in, (observation, reward, terminated,
        truncated, info) out."""
        outcome = self._attempt(self.grasp_action(self._check_action(action)))
        return self._observation(), float(outcome.success), self.terminated, self.truncated, self._info(outcome)

    def attempt(self, action: GraspAction) -> GraspOutcome:
        """One grasp as the runners ask for it, typed both ways: the action a policy decided (held
        to the action space as a step would hold it), the gripper's outcome back. What the gripper
        held leaves the table and the next frame is rendered; `terminated`, `truncated` and
        `objects_left` say where the episode stands."""
        clipped = np.clip(action.as_array(), self.action_space.low, self.action_space.high)
        return self._attempt(self.grasp_action(self._check_action(clipped)))

    @property
    def terminated(self) -> bool:
        return not self.world.objects

    @property
    def truncated(self) -> bool:
        return not self.terminated and self._attempts >= self.max_attempts

    @property
    def objects_fallen(self) -> int:
        return self._fallen

    def _attempt(self, action: GraspAction) -> GraspOutcome:
        if self._frame is None:
            raise RuntimeError("call reset() before step()")
        outcome = execute_action(self.world, action, self._frame.depth)
        if outcome.success:  # clutter removal: what the gripper holds leaves the table
            for body in outcome.held_bodies:
                obj = self.world.object_by_body(body)
                if obj is not None:
                    self.world.remove_object(obj)
        self.world.gripper.park()
        self._fallen += len(self.world.remove_fallen())
        self._attempts += 1
        self._last = outcome
        self._frame = self.world.render(self.np_random)
        return outcome

    def render(self):
        if self.render_mode != "rgb_array" or self._frame is None:
            return None
        image = self._frame.rgb.copy()
        if self._last is not None:
            cam = self.scene_spec.camera
            draw_grasp(image, cam.intrinsics, cam.world_from_camera, self._last.pose.position,
                       self._last.pose.rotation, GREEN if self._last.success else RED, self.world.gripper.spec)
        return image

    def close(self):
        if getattr(self, "world", None) is not None:
            self.world.close()
            self.world = None

    @property
    def frame(self) -> RGBD | None:
        """The current head-camera frame (segmentation included: simulator truth, for oracles)."""
        return self._frame

    # --- helpers ----------------------------------------------------------------------------
    def _observation(self) -> dict[str, np.ndarray]:
        return {"rgb": self._frame.rgb, "depth": self._frame.depth}

    def _info(self, outcome: GraspOutcome | None = None) -> dict[str, Any]:
        cam = self.scene_spec.camera
        info: dict[str, Any] = {
            "intrinsics": cam.intrinsics, "extrinsics": cam.world_from_camera,
            "objects_left": len(self.world.objects), "attempts": self._attempts,
            "objects_fallen": self._fallen, "objects_out_of_reach": self._out_of_reach(),
        }
        if outcome is not None:
            info.update(
                success=outcome.success, lifted_truth=outcome.lifted_truth, object_id=outcome.object_index,
                object_name=outcome.object_name, valid=outcome.valid, reason=outcome.reason, kind=outcome.kind,
                gap=outcome.reading.gap, pad_forces=outcome.reading.pad_forces,
                descent_blocked=outcome.descent_blocked,
                grasp_position=outcome.pose.position, grasp_rotation=outcome.pose.rotation,
            )
        return info


    def objects_out_of_reach(self) -> int:
        return self._out_of_reach()

    def _out_of_reach(self) -> int:
        """Objects on the table whose centre lies outside the reach (simulator truth, for the
        record only: policies never see it)."""
        (x0, x1), (y0, y1) = self.scene_spec.reach_bounds
        poses = self.world.object_poses()
        return int(np.sum((poses[:, 0] < x0) | (poses[:, 0] > x1) | (poses[:, 1] < y0) | (poses[:, 1] > y1)))


class TabletopGrasp6DoFEnv(TabletopGraspEnv):
    """SE(3) grasps: action = TCP position (m) + rotation vector (rad), gripper frame with
    x = approach and y = closing. The top-down planar grasp is approach = -z."""

    def _make_action_space(self) -> spaces.Box:
        (x0, x1), (y0, y1) = self.scene_spec.reach_bounds
        return spaces.Box(np.array([x0, y0, 0.0, -math.pi, -math.pi, -math.pi], np.float32),
                          np.array([x1, y1, MAX_GRASP_HEIGHT, math.pi, math.pi, math.pi], np.float32),
                          dtype=np.float32)

    def grasp_action(self, action: np.ndarray) -> GraspAction:
        return PoseGrasp(np.array(action[:3], float), matrix_from_rotvec(action[3:]))
