"""Typed records that cross module boundaries: a trial's columns are defined here, once.

The store's table, its NumPy dtypes and the CSV/NPZ exports are all derived from the fields
of `Trial`: adding a column is adding a field (and bumping `store.SCHEMA_VERSION` with a
migration).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Trial:
    """One grasp trial as stored: ids, the grasp, the gripper-sensed label, the truth beside it."""

    trial_id: int = dataclasses.field(metadata={"sql": "PRIMARY KEY"})
    """scene_index * trials_per_scene + trial_index."""
    scene_index: int
    trial_index: int
    campaign: str
    stage: int
    seed: int
    object_split: str
    """Split of the scene's objects: train, test, custom, mixed, none."""
    roi_index: int
    """Region the grasp was drawn in; -1: no region, anywhere in reach."""
    u: float
    v: float
    """Grasp point (px)."""
    x: float
    y: float
    z: float
    """Grasp (TCP) in the world (m)."""
    theta: float
    """Closing direction from world x (rad, [0, pi))."""
    angle_bin: int
    """0..17, 10 degrees each."""
    success: int
    """The label: gripper-sensed."""
    valid: int
    """0: physics failed, the label means nothing."""
    lifted_truth: int
    """Simulator truth: an object rose with the gripper (only to measure label noise)."""
    truth_object: int
    """Index of that object in the scene's objects, -1 none."""
    truth_object_name: str
    gap: float
    pad_force_left: float
    pad_force_right: float
    descent_blocked: int
    reason: str
    policy: str
    model_version: str
    prior_score: float | None
    """The choosing policy's score of the executed grasp (stage k); NULL/NaN where none."""
    seconds: float
    processing_ms: float = 0.0
    """The policy's decision time outside its model (schema 2)."""
    inference_ms: float = 0.0
    """The policy's time inside its model (schema 2)."""
    grasp_kind: str = "planar"
    """'planar': (x, y, theta) at the height the depth gives; 'pose': an SE(3) grasp, whose TCP is
    (x, y, z) and whose rotation is `rotvec_*` (schema 3; u, v are then its projection into the
    image and theta the closing axis' heading)."""
    rotvec_x: float | None = None
    rotvec_y: float | None = None
    rotvec_z: float | None = None
    """The rotation vector (rad) of a pose grasp's frame (columns: approach, closing, normal);
    NULL for planar trials (schema 3)."""
    failure_kind: str = ""
    """What happened (`sim.grasp.FAILURE_KINDS`, 'lifted', ...), from the readings and the
    simulator's truth: for failure taxonomies, never a label (schema 3)."""
    analytic_verdict: str = ""
    """A privileged judge's verdict on the executed grasp against the complete scene
    ('feasible' or why not), stored beside the gripper's label to compare the two; '' where the
    campaign named no judge (schema 3)."""
    analytic_score: float | None = None
    """That judge's score of the executed grasp; NULL where none (schema 3)."""

    def row(self) -> tuple:
        return dataclasses.astuple(self)


def _kind(hint: Any) -> tuple[str, str, bool]:
    """(SQL type, NumPy dtype, nullable) of a field's type hint."""
    nullable = typing.get_origin(hint) in (typing.Union, types.UnionType)
    base = next(a for a in typing.get_args(hint) if a is not type(None)) if nullable else hint
    return {int: ("INTEGER", "i8"), float: ("REAL", "f8"), str: ("TEXT", "U")}[base] + (nullable,)


_HINTS = typing.get_type_hints(Trial)
TRIAL_FIELDS: tuple[dataclasses.Field, ...] = dataclasses.fields(Trial)
TRIAL_COLUMNS: dict[str, str] = {f.name: _kind(_HINTS[f.name])[1] for f in TRIAL_FIELDS}
"""Trial columns and their NumPy dtypes (a nullable float reads as NaN where NULL)."""


def trial_column_sql() -> list[str]:
    """The trials table's column definitions, derived from `Trial`."""
    out = []
    for f in TRIAL_FIELDS:
        sql, _, nullable = _kind(_HINTS[f.name])
        default = "" if f.default is dataclasses.MISSING else f" DEFAULT {sql_literal(f.default)}"
        extra = f" {f.metadata['sql']}" if "sql" in f.metadata else ""
        out.append(f"{f.name} {sql}{'' if nullable else ' NOT NULL'}{default}{extra}")
    return out


def sql_literal(value: Any) -> str:
    """A default value as SQL writes it."""
    return "NULL" if value is None else repr(value)


def trial_defaults() -> dict[str, Any]:
    """Columns added after schema 1, with the value older stores read as."""
    return {f.name: f.default for f in TRIAL_FIELDS if f.default is not dataclasses.MISSING}
