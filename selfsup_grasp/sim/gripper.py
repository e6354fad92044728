"""A Baxter-like two-finger parallel gripper on a floating SE(3) base.

Gripper frame (as in S4G): x = approach (palm towards fingertips), y = closing direction
(the line joining the two finger pads), z = x cross y. The *tool centre point* (TCP) is the
point midway between the pad centres; a grasp pose is the pose of the TCP frame.

Every gripper constant lives in `GripperSpec`; `BAXTER` is the one instance the project uses.
"""

from __future__ import annotations

import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from selfsup_grasp.core.files import Digest, write_text_atomic
from selfsup_grasp.core.gripper import BAXTER, GripperSpec

# Link indices in the generated URDF, in joint order.
LEFT_FINGER, LEFT_PAD, RIGHT_FINGER, RIGHT_PAD = 0, 1, 2, 3
PADS = (LEFT_PAD, RIGHT_PAD)
FINGERS = (LEFT_FINGER, RIGHT_FINGER)


def _box_inertia(mass: float, size: tuple[float, float, float]) -> str:
    x, y, z = size
    return (
        f'<inertia ixx="{mass * (y * y + z * z) / 12:.6g}" iyy="{mass * (x * x + z * z) / 12:.6g}"'
        f' izz="{mass * (x * x + y * y) / 12:.6g}" ixy="0" ixz="0" iyz="0"/>'
    )


def _box_link(name: str, mass: float, size: tuple[float, float, float], xyz: tuple, rgba: str) -> str:
    # The inertial origin stays at the link origin (PyBullet's base calls work in the COM frame).
    dims = " ".join(f"{s:.6g}" for s in size)
    at = " ".join(f"{v:.6g}" for v in xyz)
    return f"""
  <link name="{name}">
    <inertial><origin xyz="0 0 0"/><mass value="{mass}"/>{_box_inertia(mass, size)}</inertial>
    <visual><origin xyz="{at}"/><geometry><box size="{dims}"/></geometry>
      <material name="{name}_mat"><color rgba="{rgba}"/></material></visual>
    <collision><origin xyz="{at}"/><geometry><box size="{dims}"/></geometry></collision>
  </link>"""


def gripper_urdf(spec: GripperSpec) -> str:
    """URDF text of the gripper: palm, two prismatic fingers, a fixed pad on each finger."""
    ax = spec.palm_size[0] / 2
    # Each finger's link origin sits on its pad face at the TCP depth, so joint q = 0 puts the
    # pad faces `closed_width` apart and the gap is closed_width + q_left + q_right.
    tcp = spec.tcp_offset
    finger_size = (spec.finger_length, spec.finger_thickness, spec.finger_width)
    finger_x = ax + spec.finger_length / 2 - tcp
    finger_y = spec.pad_thickness + spec.finger_thickness / 2
    pad_size = (spec.pad_length, spec.pad_thickness, spec.finger_width)
    parts = ['<robot name="baxter_like_gripper">']
    parts.append(_box_link("palm", spec.palm_mass, spec.palm_size, (0, 0, 0), "0.2 0.2 0.25 1"))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        parts.append(
            _box_link(f"{side}_finger", spec.finger_mass, finger_size,
                      (finger_x, sign * finger_y, 0), "0.3 0.3 0.35 1")
        )
        parts.append(
            _box_link(f"{side}_pad", 0.01, pad_size, (0, sign * spec.pad_thickness / 2, 0), "0.9 0.5 0.1 1")
        )
        parts.append(f"""
  <joint name="{side}_finger_joint" type="prismatic">
    <parent link="palm"/><child link="{side}_finger"/>
    <origin xyz="{tcp:.6g} {sign * spec.closed_width / 2:.6g} 0"/><axis xyz="0 {sign:g} 0"/>
    <limit lower="0" upper="{spec.finger_travel:.6g}" effort="{4 * spec.grip_force}" velocity="1"/>
  </joint>
  <joint name="{side}_pad_joint" type="fixed">
    <parent link="{side}_finger"/><child link="{side}_pad"/><origin xyz="0 0 0"/>
  </joint>""")
    parts.append("\n</robot>\n")
    return "".join(parts)


def write_gripper_urdf(spec: GripperSpec, folder: Path | None = None) -> Path:
    """Write the URDF under a name unique to `spec` (PyBullet caches URDFs by path)."""
    text = gripper_urdf(spec)
    digest = Digest(repr(sorted(asdict(spec).items()))).hex(12)
    folder = folder or Path(tempfile.gettempdir()) / "selfsup_grasp_urdfs"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"gripper_{digest}.urdf"
    if not path.exists() or path.read_text() != text:
        write_text_atomic(path, text)  # parallel workers never read a half-written file
    return path


@dataclass(frozen=True)
class GripperReading:
    """What the gripper itself senses: proprioception and pad contact forces."""

    gap: float
    """Gap between the pad faces (m), from the finger joint encoders."""
    pad_forces: tuple[float, float]
    """Total contact normal force on the left and right pads (N)."""
    finger_positions: tuple[float, float]

    def closed(self, spec: GripperSpec) -> bool:
        """The gap at the closed width (within the sensing margin): nothing as wide as the closed
        gripper is between the pads."""
        return self.gap <= spec.closed_width + spec.sense_gap_margin

    def holding(self, spec: GripperSpec) -> bool:
        """Gripper-sensed grasp: fingers stopped short of closed, with force on both pads."""
        return not self.closed(spec) and min(self.pad_forces) > spec.sense_pad_force


class Gripper:
    """The gripper body in one PyBullet client, moved through a fixed constraint."""

    def __init__(self, client: int, spec: GripperSpec = BAXTER, park_position=(0.0, 0.0, 2.0)):
        self.client = client
        self.spec = spec
        self.park_position = tuple(park_position)
        self.holding = False
        self.body = pb.loadURDF(
            str(write_gripper_urdf(spec)), self.park_position, useFixedBase=False, physicsClientId=client
        )
        for link in PADS:
            pb.changeDynamics(self.body, link, lateralFriction=spec.pad_friction,
                              spinningFriction=0.002, physicsClientId=client)
        # PyBullet ignores <mimic>: a gear constraint couples the mirrored fingers.
        gear = pb.createConstraint(self.body, LEFT_FINGER, self.body, RIGHT_FINGER, pb.JOINT_GEAR,
                                   [0, 1, 0], [0, 0, 0], [0, 0, 0], physicsClientId=client)
        pb.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=50, physicsClientId=client)
        self.base_constraint = pb.createConstraint(
            self.body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], self.park_position,
            physicsClientId=client,
        )
        self.teleport(self.park_position, (0, 0, 0, 1))
        self.open()

    # --- base -------------------------------------------------------------------------------
    def base_pose_for_tcp(self, tcp_pos, tcp_quat) -> tuple[np.ndarray, tuple]:
        """Base (palm centre) pose that puts the TCP at the given world pose."""
        rot = np.array(pb.getMatrixFromQuaternion(tcp_quat)).reshape(3, 3)
        return np.asarray(tcp_pos, float) - rot[:, 0] * self.spec.tcp_offset, tuple(tcp_quat)

    def teleport(self, base_pos, base_quat) -> None:
        """Jump to a pose with zero velocity: only for the pre-grasp and park poses."""
        pb.resetBasePositionAndOrientation(self.body, base_pos, base_quat, physicsClientId=self.client)
        pb.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        self.command(base_pos, base_quat)

    def command(self, base_pos, base_quat) -> None:
        """Set the constraint's target pose; the physics moves the base there."""
        pb.changeConstraint(self.base_constraint, jointChildPivot=list(base_pos),
                            jointChildFrameOrientation=list(base_quat),
                            maxForce=self.spec.base_max_force, physicsClientId=self.client)

    def base_pose(self) -> tuple[np.ndarray, tuple]:
        pos, quat = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        return np.array(pos), quat

    def park(self) -> None:
        """Move out of the camera's view, fully open."""
        self.teleport(self.park_position, (0, 0, 0, 1))
        self.open()

    # --- fingers ----------------------------------------------------------------------------
    def open(self) -> None:
        """Snap the fingers fully open and keep them there (only in free space)."""
        self.holding = False
        for joint in FINGERS:
            pb.resetJointState(self.body, joint, self.spec.finger_travel, 0.0, physicsClientId=self.client)
        pb.setJointMotorControlArray(self.body, FINGERS, pb.POSITION_CONTROL,
                                     targetPositions=[self.spec.finger_travel] * 2,
                                     forces=[self.spec.close_force] * 2, physicsClientId=self.client)

    def start_closing(self) -> None:
        """Close slowly: velocity control at `close_speed`, limited to `close_force`."""
        self.holding = False
        pb.setJointMotorControlArray(self.body, FINGERS, pb.VELOCITY_CONTROL,
                                     targetVelocities=[-self.spec.close_speed] * 2,
                                     forces=[self.spec.close_force] * 2, physicsClientId=self.client)

    def hold(self) -> None:
        """Switch to torque control at `grip_force`: holds far better than position control."""
        pb.setJointMotorControlArray(self.body, FINGERS, pb.VELOCITY_CONTROL,
                                     forces=[0, 0], physicsClientId=self.client)
        self.holding = True

    def before_step(self) -> None:
        """PyBullet clears joint torques after every step: re-apply the grip each step.

        Bullet's joint limit is soft (60 N pushes a finger 1.6 mm past it), so the grip fades
        to zero over the first `stop_softness` past the closed limit, like a hard stop: an
        object thinner than the closed width is never squeezed."""
        if self.holding:
            positions, _ = self.finger_states()
            forces = [-self.spec.grip_force * min(1.0, max(0.0, 1.0 + q / self.spec.stop_softness))
                      for q in positions]
            pb.setJointMotorControlArray(self.body, FINGERS, pb.TORQUE_CONTROL, forces=forces,
                                         physicsClientId=self.client)

    def wrist_force(self) -> float:
        """Magnitude of the force (N) the base constraint exerts: a wrist force sensor."""
        return float(np.linalg.norm(pb.getConstraintState(self.base_constraint, physicsClientId=self.client)[:3]))

    def finger_states(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(positions, velocities) of the two finger joints."""
        states = pb.getJointStates(self.body, FINGERS, physicsClientId=self.client)
        return (states[0][0], states[1][0]), (states[0][1], states[1][1])

    def read_gap(self) -> float:
        """Gap between the pad faces (m), from the finger joint encoders."""
        return self.spec.gap_from_joints(*self.finger_states()[0])

    def read(self) -> GripperReading:
        """Sense the gap (encoders) and the normal force on each pad (tactile pads)."""
        (left, right), _ = self.finger_states()
        forces = tuple(
            float(sum(c[9] for c in pb.getContactPoints(bodyA=self.body, linkIndexA=pad,
                                                        physicsClientId=self.client)))
            for pad in PADS
        )
        return GripperReading(gap=self.spec.gap_from_joints(left, right), pad_forces=forces,
                              finger_positions=(left, right))

    def touching(self) -> set[int]:
        """Bodies in contact with the pads (simulator truth, for recording only)."""
        return {c[2] for pad in PADS
                for c in pb.getContactPoints(bodyA=self.body, linkIndexA=pad, physicsClientId=self.client)}
