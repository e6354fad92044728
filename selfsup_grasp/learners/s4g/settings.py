"""The S4G labeller's constants: one frozen dataclass, stored whole in every label set's identity.

Two rule sets judge a frame. `executor` (the default) models the grasp `sim.grasp` performs
(`executor_model.py`): the guarded descent stops on contact, each pad closes to its first
contact, the contacts hold by the pads' friction. `s4g` is S4G's released labeller: a fixed
pose, every solid grown by +-5 mm perturbations, a table clearance, |cos a1 cos a2| >= 0.95.
Knobs that only one rule set reads say so; the ones whose value depends on the rule set are
None by default and take that rule set's value, so a stored identity always holds the value
used.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from selfsup_grasp.core.config import added

RULES = ("executor", "s4g")
HEADS = ("anchored", "free")
"""How the net places the grasp centre (`net.py`): from the point in the grasp's frame, or free."""
PRECISIONS = ("float32", "bfloat16")
"""What the net's layers compute in while training (`s4g train --precision`); its heads, loss,
weights and every decision stay float32."""
TARGETS = ("normal", "vertical", "best")
S4G_DEFAULTS = dict(depths=(0.0, 0.01), perturbation=0.005, table_clearance=0.005, width_margin=0.004,
                    target="vertical")
"""S4G's released values (and the target rule every label set before issue 34 used)."""
EXECUTOR_DEFAULTS = dict(depths=(0.0, 0.006, 0.012), perturbation=0.0, table_clearance=0.0, width_margin=0.0,
                         target="normal")
"""Back-off depths that keep the contact line on the 25 mm pads (the stop does the rest); no
perturbation: the executor reaches the commanded pose to within a millimetre (measured in
`s4g agreement`); the table is met, not kept at a distance; the width window is the gripper's."""


@dataclass(frozen=True)
class LabelSettings:
    """Constants of the labeller (metres, radians); S4G's released values where it has them."""

    rules: str = "executor"
    """'executor': the grasp our executor performs; 's4g': S4G's released rules (see above)."""
    voxel: float = 0.004
    """Surface point spacing (S4G: 4 mm voxels)."""
    antipodal_threshold: float = 0.95
    """`s4g` rules: minimum |cos a1 cos a2| of a contact pair (S4G: 0.95)."""
    width_margin: float | None = None
    """A pair must be this much narrower than the open gripper and wider than the closed one."""
    max_pairs: int = 96
    """Contact pairs kept per object (drawn evenly by farthest point sampling of their centres);
    twice the 48 of the first label sets, which left the kept frame to the sampler's luck
    (`s4g consistency`)."""
    approaches: int = 12
    """Approach directions about each contact line (S4G: 12, 30 degrees apart)."""
    depths: tuple[float, ...] | None = None
    """TCP positions back along the approach from the contact line (m): the contacts may lie
    anywhere on the 25 mm pads (S4G's shipped model classifies four back-off depths)."""
    approach_distance: float = 0.25
    """Length of the approach sweep: the grasp protocol's pre-grasp distance."""
    guarded_distance: float = 0.03
    """`executor` rules: the last stretch of the approach taken with the force guard (the
    protocol's contact zone): a contact before it is a crash, one inside it stops the gripper."""
    friction: float = 0.6
    """`executor` rules: the friction coefficient the contacts are tested against: the lowest
    an object draws (0.6) times the pads' (1.0), which PyBullet multiplies."""
    contact_patch: float = 0.003
    """`executor` rules: points within this of a pad's first contact along the closing axis form its patch."""
    thin_margin: float = 0.001
    """`executor` rules: a span within this above the closed width closes to the limit."""
    normal_cone: float = 60.0
    """`executor` rules: the largest angle (degrees) of a contact patch's surface normal to the
    closing axis (0: not tested; a flat pad holds a slanted face at its edge)."""
    min_closing_points: int = 8
    """Fewer surface points than this between the pads: not a grasp."""
    min_contact_depth: float = 0.0
    """`executor` rules: contacts nearer the fingertips than this (m, along the approach) are too shallow."""
    table_touch: float = 0.001
    """`executor` rules: where the descent stops on the table, a finger this near it is on it too
    (m); both fingers on it are pressed there, and neither closes."""
    perturbation: float | None = None
    """`s4g` rules: TCP offsets along closing and normal (S4G: +-5 mm, 3 x 3)."""
    table_clearance: float | None = None
    """`s4g` rules: the swept gripper's corners stay this far above the table (S4G: 5 mm)."""
    assign_radius: float = 0.01
    """A viewed point takes the frame of its nearest complete-scene point within this (S4G: 1 cm)."""
    occupancy_log: float = 6.0
    """Occupancy score min(ln |P_close|, this) / this."""
    geometry: str = "amodal"
    """'amodal': check frames against the complete scene; 'visible': against the view cloud only."""
    target: str | None = None
    """Which feasible frame a point keeps among those whose closing region holds it (one
    unambiguous target per point, a function of the geometry, not of which pairs were
    sampled). 'normal': the approach nearest the point's inward normal (in `tilt_bin` steps:
    top faces get vertical grasps, side walls side grasps), then the narrowest grasp
    (`width_bin`), then the closing line nearest the point (`line_bin`), then the score.
    'vertical': the same with the approach's angle to straight down first. 'best': the
    highest score (S4G's rule; near ties make it a coin toss between valid grasps)."""
    choices: int = added(1)
    """Feasible frames kept per point, the target first and then the next by the target rule:
    a point that several grasps hold has several right answers, and the net is taught the one
    nearest its own guess (`s4g_loss`), not the mean of them."""
    anchor: bool = added(False)
    """`executor` rules: each point's frames slid across the pads onto the point (the point on the
    pads' mid-plane, as the anchored net places it) and judged again; where the slid frame holds
    it replaces the frame, score and stopped TCP. The pair sampler spreads a frame's pads
    anywhere across a point (+-9 mm, uniform), which no net can learn from the point."""
    tilt_bin: float = 15.0
    """Degrees that count as one step of the 'normal' and 'vertical' rules."""
    width_bin: float = 0.005
    line_bin: float = 0.003
    sampler_seed: int = 0
    """Seed of the contact-pair sampler (0: the surface sampler's stream goes on, as before);
    another value relabels the same surfaces with other pairs (the label-consistency check)."""

    def __post_init__(self) -> None:
        if self.rules not in RULES:
            raise ValueError(f"rules must be one of {', '.join(RULES)}, got {self.rules!r}")
        for name, value in (S4G_DEFAULTS if self.rules == "s4g" else EXECUTOR_DEFAULTS).items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        object.__setattr__(self, "depths", tuple(float(d) for d in self.depths))
        if self.anchor and self.rules != "executor":
            raise ValueError("anchor needs the executor rules (the executor model judges the slid frames)")
        if self.geometry not in ("amodal", "visible"):
            raise ValueError(f"geometry must be 'amodal' or 'visible', got {self.geometry!r}")
        if self.target not in TARGETS:
            raise ValueError(f"target must be one of {', '.join(TARGETS)}, got {self.target!r}")
        if self.tilt_bin <= 0 or self.width_bin <= 0 or self.line_bin <= 0:
            raise ValueError(f"tilt_bin, width_bin and line_bin must be > 0, got {self.tilt_bin}, {self.width_bin}, "
                             f"{self.line_bin}")
        if self.choices < 1 or (self.choices > 1 and self.target == "best"):
            raise ValueError(f"choices must be >= 1, and 1 under the 'best' target (no order beyond the first), "
                             f"got choices={self.choices} target={self.target!r}")
        if self.voxel <= 0 or self.max_pairs <= 0 or self.approaches <= 0 or not self.depths:
            raise ValueError("voxel, max_pairs and approaches must be > 0 and depths not empty")
        if self.friction <= 0 or self.guarded_distance < 0 or self.contact_patch <= 0 or not 0 <= self.normal_cone < 90:
            raise ValueError(f"friction and contact_patch must be > 0, guarded_distance >= 0 and 0 <= normal_cone "
                             f"< 90, got friction={self.friction} contact_patch={self.contact_patch} "
                             f"guarded_distance={self.guarded_distance} normal_cone={self.normal_cone}")

    def as_dict(self) -> dict:
        return asdict(self)
