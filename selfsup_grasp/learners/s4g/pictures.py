"""Pictures of S4G labels: the complete cloud and the view cloud, feasible grasps as gripper
wireframes coloured by score, from the top and from the side."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selfsup_grasp.core.gripper import BAXTER, GripperSpec
from selfsup_grasp.core.gripper_boxes import GripperBoxes
from selfsup_grasp.core.plotting import figure, pyplot
from selfsup_grasp.learners.s4g.label_store import LabelledScene

EDGES = [(0, 1), (0, 2), (0, 4), (1, 3), (1, 5), (2, 3), (2, 6), (3, 7), (4, 5), (4, 6), (5, 7), (6, 7)]


def gripper_segments(rotation: np.ndarray, position: np.ndarray, spec: GripperSpec = BAXTER) -> np.ndarray:
    """Line segments (S x 2 x 3, world) of the open gripper's finger and palm boxes at a pose."""
    boxes = GripperBoxes.of(spec, 0.0)
    segments = []
    for box in boxes.solids:
        if "pad" in box.name:
            continue
        corners = np.array([[x, y, z] for x in (box.low[0], box.high[0]) for y in (box.low[1], box.high[1])
                            for z in (box.low[2], box.high[2])])
        world = corners @ rotation.T + position
        segments.extend([(world[a], world[b]) for a, b in EDGES])
    return np.array(segments)


def label_picture(scene: LabelledScene, path: str | Path, max_grasps: int = 40) -> Path:
    """Top and side views: the complete cloud with the best feasible grasps drawn, and the
    view cloud coloured by its label (grey: no grasp; colour: score class)."""
    from matplotlib.collections import LineCollection

    plt = pyplot()
    a = scene.arrays
    feasible = np.flatnonzero(a["frame_scores"] > 0)
    best = feasible[np.argsort(-a["frame_scores"][feasible])][:max_grasps]
    cmap = plt.get_cmap("viridis")
    with figure(path, 2, 2, dpi=110, tight=False, figsize=(12, 7), sharex="col", sharey="col",
                gridspec_kw={"width_ratios": [1, 1.2]}) as (fig, axes):
        for col, (axis_a, axis_b, name) in enumerate(((0, 1, "top (x, y)"), (0, 2, "side (x, z)"))):
            ax = axes[0, col]
            ax.scatter(a["complete"][:, axis_a], a["complete"][:, axis_b], s=1, c="0.6")
            for f in best[::-1]:
                segments = gripper_segments(a["frame_rotations"][f], a["frame_positions"][f])[:, :, [axis_a, axis_b]]
                ax.add_collection(LineCollection(segments, colors=[cmap(float(a["frame_scores"][f]))], linewidths=0.8))
            ax.set_title(f"complete scene, {len(best)} best of {len(feasible)} feasible grasps, {name}", fontsize=9)
            ax = axes[1, col]
            labelled = a["classes"] > 0
            ax.scatter(a["view_points"][~labelled, axis_a], a["view_points"][~labelled, axis_b], s=1, c="0.75")
            points = ax.scatter(a["view_points"][labelled, axis_a], a["view_points"][labelled, axis_b], s=2,
                                c=a["scores"][labelled].astype(float), cmap=cmap, vmin=0, vmax=1)
            ax.set_title(f"view cloud: {int(labelled.sum())} of {len(labelled)} points with a grasp, {name}",
                         fontsize=9)
        for ax in axes.ravel():
            ax.set_aspect("equal")
            ax.autoscale()
            ax.tick_params(labelsize=7)
        fig.colorbar(points, ax=axes, shrink=0.6, label="analytic score")
        names = ", ".join(o["name"] for o in scene.objects)
        fig.suptitle(f"S4G labels, scene {scene.scene_index}: {names}", fontsize=10)
    return Path(path)
