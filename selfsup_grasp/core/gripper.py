"""The gripper's constants: one frozen dataclass, the single source of truth for its geometry.

Gripper frame (as in S4G): x = approach (palm towards fingertips), y = closing direction
(the line joining the two finger pads), z = x cross y. The tool centre point (TCP) is midway
between the pad centres. `sim.gripper` builds the physical gripper from this spec; learners
and perception read widths from it without importing the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GripperSpec:
    """Geometry (metres, kilograms), forces (newtons) and speeds (m/s) of the gripper."""

    open_width: float = 0.075
    """Gap between the pad faces when fully open."""
    closed_width: float = 0.037
    """Gap between the pad faces when fully closed; anything thinner cannot be held."""
    finger_length: float = 0.08
    """Palm face to fingertip, along the approach axis."""
    finger_thickness: float = 0.008
    """Finger plate thickness along the closing axis (behind the pad)."""
    finger_width: float = 0.02
    """Finger and pad width along the gripper z axis."""
    pad_length: float = 0.025
    """Pad extent along the approach axis, flush with the fingertip."""
    pad_thickness: float = 0.004
    palm_size: tuple[float, float, float] = (0.03, 0.14, 0.04)
    """Palm box extents along (approach, closing, z)."""
    palm_mass: float = 0.5
    finger_mass: float = 0.05
    pad_friction: float = 1.0
    close_speed: float = 0.08
    """Speed of each finger while closing (slowly, until contact or the closed limit)."""
    close_force: float = 20.0
    """Force limit per finger while closing at `close_speed`."""
    grip_force: float = 60.0
    """Force per finger held by torque control once the fingers have stopped."""
    stop_softness: float = 0.0003
    """Past the closed limit, the grip fades to zero over this distance (m)."""
    base_max_force: float = 300.0
    """Force limit of the constraint that drives the floating base."""
    sense_gap_margin: float = 0.0005
    """A gap this far above `closed_width` means the fingers stopped on something. Closing
    on nothing reads at most `closed_width`, so half a millimetre keeps real 38 mm grasps."""
    sense_pad_force: float = 1.0
    """Minimum contact normal force on each pad (N) for 'holding'."""

    @property
    def finger_travel(self) -> float:
        """Joint range of each finger: zero at fully closed, this at fully open."""
        return (self.open_width - self.closed_width) / 2

    @property
    def tcp_offset(self) -> float:
        """Distance along the approach axis from the palm centre (base link origin) to the TCP."""
        return self.palm_size[0] / 2 + self.finger_length - self.pad_length / 2

    @property
    def pad_height(self) -> float:
        """How far the pads reach past the TCP along the approach axis."""
        return self.pad_length / 2

    def gap_from_joints(self, left: float, right: float) -> float:
        """Gap between the pad faces (m) from the two finger joint positions."""
        return self.closed_width + left + right


BAXTER = GripperSpec()
