import numpy as np
import pytest

from selfsup_grasp.core.geometry import CameraSpec, backproject, depth_from_buffer, project
from selfsup_grasp.sim.camera import with_sensor_noise
from selfsup_grasp.sim.objects import ObjectSpec


def test_depth_buffer_conversion_endpoints():
    z = depth_from_buffer(np.array([0.0, 1.0]), near=0.3, far=2.0)
    assert z == pytest.approx([0.3, 2.0])


def test_table_backprojects_to_z_zero(world):
    world.load_objects([])
    frame = world.render()  # no noise
    points = backproject(frame.depth, world.spec.camera.intrinsics, world.spec.camera.world_from_camera)
    table = frame.segmentation.ravel() == world.table
    assert table.mean() > 0.9
    assert np.abs(points[table, 2]).max() < 1e-3  # metres


def test_projection_matches_the_render(world):
    # A flat tile: its silhouette's centroid is its centre's projection (no visible sides).
    world.load_objects([ObjectSpec("box", size=(0.08, 0.06, 0.002), position=(0.1, -0.05))])
    frame = world.render()
    cam = world.spec.camera
    rows, cols = np.nonzero(frame.segmentation == world.objects[0].body)
    centre = project(np.array([[0.1, -0.05, 0.002]]), cam.intrinsics, cam.world_from_camera)[0]
    assert centre == pytest.approx([cols.mean(), rows.mean()], abs=0.3)  # pixels


def test_object_top_height_from_depth(world):
    world.load_objects([ObjectSpec("box", size=(0.05, 0.05, 0.06), position=(0.1, -0.05))])
    frame = world.render()
    cam = world.spec.camera
    rows, cols = np.nonzero(frame.segmentation == world.objects[0].body)
    top = backproject(frame.depth, cam.intrinsics, cam.world_from_camera, np.c_[cols, rows])
    assert np.median(top[:, 2]) == pytest.approx(0.06, abs=1e-3)


def test_project_inverts_backproject():
    cam = CameraSpec(eye=(0.1, -0.2, 0.9), target=(0.0, 0.05, 0.0))
    depth = np.full((cam.height, cam.width), 0.8, np.float32)
    pixels = np.array([[10.0, 20.0], [160.0, 120.0], [300.0, 230.0]])
    points = backproject(depth, cam.intrinsics, cam.world_from_camera, pixels)
    assert project(points, cam.intrinsics, cam.world_from_camera) == pytest.approx(pixels, abs=1e-6)


def test_noise_is_seeded(world):
    world.load_objects([])
    a = world.render(np.random.default_rng(4))
    b = world.render(np.random.default_rng(4))
    clean = world.render()
    assert np.array_equal(a.depth, b.depth) and np.array_equal(a.rgb, b.rgb)
    assert not np.array_equal(a.depth, clean.depth)


def test_noise_on_one_render_is_the_noisy_render(world):
    """Why the MOG background renders the empty table once: a noisy render is the clean render
    with the sensor noise added, and the next draw of the same rng gives the next frame."""
    world.load_objects([ObjectSpec("box", size=(0.05, 0.05, 0.05), position=(0.0, 0.0))])
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    rendered = [world.render(rng_a) for _ in range(3)]
    clean = world.render()
    added = [with_sensor_noise(clean, world.spec.camera, rng_b) for _ in range(3)]
    for a, b in zip(rendered, added):
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    assert not np.array_equal(rendered[0].rgb, rendered[1].rgb) and not np.array_equal(clean.rgb, added[0].rgb)


def test_bad_camera_is_rejected():
    with pytest.raises(ValueError, match="near"):
        CameraSpec(near=2.0, far=1.0)


def test_wrist_camera_sees_the_object_below(world):
    from selfsup_grasp.sim.grasp import GraspPose
    world.load_objects([ObjectSpec("box", size=(0.05, 0.05, 0.05), position=(0.0, 0.0))])
    pose = GraspPose.top_down(0.0, 0.0, 0.2, 0.0)
    world.gripper.teleport(*world.gripper.base_pose_for_tcp(pose.position, pose.quaternion))
    frame = world.render_wrist()
    world.gripper.park()
    rows, cols = np.nonzero(frame.segmentation == world.objects[0].body)
    assert len(rows) > 100  # seen between the fingers, near the image centre
    assert abs(rows.mean() - 59.5) < 5 and abs(cols.mean() - 79.5) < 5
    assert (frame.segmentation == world.gripper.body).any()  # and so are the pads
