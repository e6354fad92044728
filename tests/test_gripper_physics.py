"""Physical validity on exact scenes: the gripper-sensed label is right, and agrees with truth."""

import math

import numpy as np
import pytest

from selfsup_grasp.sim.grasp import FAST_PROTOCOL, PROTOCOL, execute_grasp, planar_grasp_pose
from selfsup_grasp.sim.gripper import BAXTER, gripper_urdf
from selfsup_grasp.sim.objects import ObjectSpec


def grasp(world, objects, x, y, theta, protocol=PROTOCOL):
    world.load_objects(objects)
    frame = world.render()
    pose = planar_grasp_pose(frame.depth, world.spec.camera, x, y, theta, world.gripper.spec)
    outcome = execute_grasp(world, pose, protocol)
    world.gripper.park()
    assert outcome.valid, outcome.reason
    return outcome


BOX = ObjectSpec("box", size=(0.04, 0.12, 0.05), position=(0.02, -0.03), mass=0.2)


def test_box_lifted_across_its_narrow_side(world):
    o = grasp(world, [BOX], 0.02, -0.03, 0.0)  # closing along x: across the 40 mm side
    assert o.success and o.lifted_truth
    assert o.reading.gap == pytest.approx(0.04, abs=0.002)
    assert min(o.reading.pad_forces) > BAXTER.sense_pad_force


def test_box_not_lifted_across_its_wide_side(world):
    o = grasp(world, [BOX], 0.02, -0.03, math.pi / 2)  # 120 mm: wider than the 75 mm opening
    assert not o.success and not o.lifted_truth


@pytest.mark.parametrize("theta", [0.0, math.pi / 4, math.pi / 2])
def test_thin_plate_is_never_a_success(world, theta):
    """A 2 cm plate is thinner than the closed fingers: across it, or diagonally, they close on
    nothing (the gap says so); along its 10 cm, wider than the opening, the descent is blocked."""
    plate = ObjectSpec("box", size=(0.02, 0.10, 0.06), position=(0.0, 0.0))
    assert 0.02 < BAXTER.closed_width
    o = grasp(world, [plate], 0.0, 0.0, theta)
    assert not o.success and not o.lifted_truth
    assert o.reading.closed(BAXTER)
    assert o.descent_blocked == (theta > 1.0)


@pytest.mark.parametrize("theta", np.linspace(0, math.pi, 6, endpoint=False).tolist())
def test_cylinder_lifted_from_any_angle(world, theta):
    cylinder = ObjectSpec("cylinder", size=(0.05, 0.08), position=(-0.05, 0.04))
    o = grasp(world, [cylinder], -0.05, 0.04, theta)
    assert o.success and o.lifted_truth
    assert o.reading.gap == pytest.approx(0.05, abs=0.002)


def test_empty_spot_fails(world):
    o = grasp(world, [BOX], -0.15, 0.15, 0.3)
    assert not o.success and not o.lifted_truth
    assert o.reading.closed(BAXTER)


def test_the_fast_protocol_stops_where_the_fingers_closed_on_nothing(world):
    empty = grasp(world, [BOX], -0.15, 0.15, 0.3, FAST_PROTOCOL)
    assert not empty.success and empty.reading.closed(BAXTER) and "lift" not in empty.phases
    standard = grasp(world, [BOX], -0.15, 0.15, 0.3)
    assert standard.steps - empty.steps == sum(standard.phases[p][0] for p in ("lift", "hold"))
    held = grasp(world, [BOX], 0.02, -0.03, 0.0, FAST_PROTOCOL)  # something between the pads: lifted
    assert held.success and held.lifted_truth and "hold" in held.phases


def test_grasp_on_an_empty_table_fails(world):
    o = grasp(world, [], 0.0, 0.0, 1.0)
    assert not o.success and not o.lifted_truth and o.object_index == -1


def test_sphere_lift_names_the_object(world):
    objects = [BOX, ObjectSpec("sphere", size=(0.05,), position=(-0.1, 0.1), name="ball")]
    o = grasp(world, objects, -0.1, 0.1, 0.7)
    assert o.success and o.lifted_truth
    assert o.object_index == 1 and o.object_name == "ball"


def test_urdf_keeps_com_at_link_origins():
    text = gripper_urdf(BAXTER)
    assert text.count('<inertial><origin xyz="0 0 0"/>') == 5  # palm, two fingers, two pads


def test_gripper_constants_are_consistent():
    assert BAXTER.open_width == 0.075 and BAXTER.closed_width == 0.037
    assert BAXTER.finger_travel == pytest.approx((0.075 - 0.037) / 2)


def test_physics_failures_are_detected(world):
    import pybullet as pb

    from selfsup_grasp.sim.grasp import PROTOCOL, physics_failure
    world.load_objects([BOX])
    assert physics_failure(world, PROTOCOL, world.gripper.read()) == ""
    pb.resetBaseVelocity(world.objects[0].body, [0, 0, 20.0], [0, 0, 0], physicsClientId=world.client)
    assert "flew off" in physics_failure(world, PROTOCOL, world.gripper.read())
    world.load_objects([BOX])
    pb.resetJointState(world.gripper.body, 0, -0.01, physicsClientId=world.client)
    assert "past their limits" in physics_failure(world, PROTOCOL, world.gripper.read())
