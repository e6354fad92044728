"""What a campaign holds: counts and rates (tables), ROI pictures, a contact sheet of trials."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from selfsup_grasp.core.angles import ANGLE_BINS
from selfsup_grasp.data.trial_store import TrialStore
from selfsup_grasp.evaluation.stats import Rate
from selfsup_grasp.evaluation.tables import write_table
from selfsup_grasp.viz import grid, roi_picture, save_rgb, trial_tile


def campaign_stats(store: TrialStore) -> dict[str, Any]:
    """Counts of a store: trials, validity, labels per angle bin and object split, label noise."""
    t = store.trials()
    valid = t["valid"] == 1
    success = (t["success"] == 1) & valid
    agree = (t["success"] == t["lifted_truth"]) & valid
    wall = float(store.meta("wall_seconds") or 0)
    disk = sum(p.stat().st_size for p in store.path.parent.glob(store.path.name + "*"))
    n = len(valid)

    def rate(k: int, m: int) -> dict[str, Any]:
        r = Rate(int(k), int(m))
        return {"k": r.k, "n": r.n, "rate": r.value, "interval": list(r.interval)}

    return {
        "trials": n, "scenes": len(store.scene_indices()), "valid": int(valid.sum()),
        "successes": int(success.sum()), "success_rate": rate(success.sum(), valid.sum()),
        "invalid_share": rate(n - valid.sum(), n),
        "label_agreement": rate(agree.sum(), valid.sum()),
        "per_angle_bin": [rate(success[t["angle_bin"] == b].sum(), (valid & (t["angle_bin"] == b)).sum())
                          for b in range(ANGLE_BINS)],
        "per_split": {s: rate(success[t["object_split"] == s].sum(), (valid & (t["object_split"] == s)).sum())
                      for s in sorted(set(t["object_split"].tolist()))},
        "wall_seconds": wall, "trials_per_second": n / wall if wall else None,
        "disk_bytes": disk, "bytes_per_trial": disk / n if n else None,
    }


def _fmt(r: dict[str, Any]) -> str:
    return str(Rate(r["k"], r["n"]))


def stats_rows(stats: dict[str, Any]) -> list[tuple[str, str]]:
    rows = [
        ("trials", str(stats["trials"])), ("scenes", str(stats["scenes"])),
        ("valid", str(stats["valid"])), ("invalid share", _fmt(stats["invalid_share"])),
        ("success rate (gripper-sensed)", _fmt(stats["success_rate"])),
        ("label agrees with simulator truth", _fmt(stats["label_agreement"])),
    ]
    rows += [(f"split {s}: success", _fmt(r)) for s, r in stats["per_split"].items()]
    rows += [(f"angle bin {10 * b:3d}-{10 * b + 10} deg: success", _fmt(r))
             for b, r in enumerate(stats["per_angle_bin"])]
    tps = stats["trials_per_second"]
    rows += [("trials/s (wall, all runs)", f"{tps:.1f}" if tps else "-"),
             ("disk bytes per trial", f"{stats['bytes_per_trial']:.0f}" if stats["bytes_per_trial"] else "-")]
    return rows


def write_report(store: TrialStore, out: str | Path, roi_scenes: int = 3, tiles: int = 48,
                 patch_px: int = 48) -> dict[str, Any]:
    """summary.md/.csv, stats.json, roi_scene_*.png and contact_sheet.png under `out`."""
    out = Path(out)
    stats = campaign_stats(store)
    write_table(out, "summary", ["figure", "value"], stats_rows(stats), title=f"Campaign {out.name}")
    (out / "stats.json").write_text(json.dumps(stats, indent=2))
    scenes = store.scene_indices()
    for k in scenes[:roi_scenes]:
        scene = store.scene(k)
        mask = scene.roi_mask
        count, _, boxes, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        save_rgb(out / f"roi_scene_{k:05d}.png", roi_picture(scene.rgb, mask, [tuple(b[:4]) for b in boxes[1:]]),
                 scale=2)
    t = store.trials("valid = 1")
    if len(t["trial_id"]):
        # Half successes, half failures where there are enough, in trial order.
        wins, losses = np.flatnonzero(t["success"] == 1), np.flatnonzero(t["success"] == 0)
        picks = sorted([*wins[:tiles // 2], *losses[:tiles - min(len(wins), tiles // 2)]])[:tiles]
        cache: dict[int, dict[str, Any]] = {}
        sheet = []
        for i in picks:
            k = int(t["scene_index"][i])
            scene = cache.setdefault(k, store.scene(k))
            sheet.append(trial_tile(scene.rgb, scene.intrinsics, scene.extrinsics, t["u"][i], t["v"][i],
                                    t["x"][i], t["y"][i], t["z"][i], t["theta"][i], bool(t["success"][i]), patch_px))
        save_rgb(out / "contact_sheet.png", grid(sheet, columns=8))
    return stats
